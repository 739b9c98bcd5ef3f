"""The synthetic hand: determinism, gestures that look like themselves, occlusions, glove script."""

from __future__ import annotations

import numpy as np
import pytest

from hrc.glove.emulator import GloveEmulator
from hrc.mocap.sim import SIM_TABLE, GestureSchedule, Segment, SimHand
from hrc.mocap.table import TableFrame

PERIOD = 0.0115


def _one(gesture: str, duration: float = 3.0, **kw: object) -> GestureSchedule:
    return GestureSchedule(
        (
            Segment("stand", 0.0, 1.0),
            Segment(gesture, 1.0, duration, **kw),  # type: ignore[arg-type]
            Segment("stand", 1.0 + duration, 1.0),
        ),
        seed=3,
    )


def test_deterministic_with_seed() -> None:
    a, b = GestureSchedule.generate(7, 30.0), GestureSchedule.generate(7, 30.0)
    assert a == b
    assert a != GestureSchedule.generate(8, 30.0)
    assert a.glove_script() == b.glove_script()
    ha, hb = SimHand(a, 5), SimHand(b, 5)
    for k in (0, 17, 1234, 2999):
        oa, ob = ha.observation(k / 100, k), hb.observation(k / 100, k)
        np.testing.assert_array_equal(oa.world, ob.world)
        assert oa.visible == ob.visible
    # Pure: asking out of order gives the same answers.
    late = SimHand(a, 5).observation(29.99, 2999)
    np.testing.assert_array_equal(late.world, ha.observation(29.99, 2999).world)


def test_generate_covers_the_duration_with_both_gestures() -> None:
    s = GestureSchedule.generate(1, 60.0)
    assert s.duration_s == pytest.approx(60.0)
    kinds = {seg.gesture for seg in s.segments}
    assert kinds == {"stand", "wave", "grab"}
    assert s.label_at(-1.0) == "stand" and s.label_at(61.0) == "stand"
    for seg in s.segments:
        assert s.label_at(seg.start_s + seg.duration_s / 2) == seg.gesture
    assert len({seg.hand_scale for seg in s.segments}) == 1  # one person


def test_schedule_validation() -> None:
    with pytest.raises(ValueError, match="back to back"):
        GestureSchedule((Segment("stand", 0.0, 1.0), Segment("wave", 1.5, 1.0)))
    with pytest.raises(ValueError, match="start at 0"):
        GestureSchedule((Segment("stand", 1.0, 1.0),))
    with pytest.raises(ValueError, match="gesture"):
        Segment("jump", 0.0, 1.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="duration_s"):
        Segment("stand", 0.0, 0.0)


def test_grab_presses_and_fingertips_converge() -> None:
    s = _one("grab", 3.0, amplitude=1.3, target_mm=(150.0, 100.0))
    script = s.glove_script(PERIOD)
    assert len(script) == pytest.approx(s.duration_s / PERIOD, abs=1)

    def pressure(t: float) -> float:
        return float(np.mean(script[round(t / PERIOD)]))

    rest, held = pressure(0.5), pressure(2.6)
    assert rest < 20 and held > 150
    assert max(max(p) for p in script) == 255  # a strong grip saturates some fingers
    spread = [
        float(np.linalg.norm(s.fingertips_table(t) - s.fingertips_table(t).mean(0), axis=1).mean())
        for t in (0.5, 2.6)
    ]
    assert spread[1] < 0.5 * spread[0]  # fingertips close on the object
    # The hand went to the object: the grasp point is near the target, low over the table.
    centre = s.fingertips_table(2.6).mean(axis=0)
    assert np.linalg.norm(centre[:2] - [150.0, 100.0]) < 60.0
    assert s.label_at(2.6) == "grab" and s.label_at(0.5) == "stand"


def test_wave_oscillates_and_does_not_press() -> None:
    hz = 2.0
    s = _one("wave", 4.0, speed=hz, amplitude=100.0)
    t = np.arange(1.6, 4.4, 0.01)  # the middle of the wave, hand raised
    x = np.array([s.fingertips_table(ti)[2, 0] for ti in t])
    z = np.array([s.fingertips_table(ti)[2, 2] for ti in t])
    assert z.min() > 200.0  # raised, fingers up
    spectrum = np.abs(np.fft.rfft(x - x.mean()))
    freqs = np.fft.rfftfreq(len(x), 0.01)
    assert freqs[spectrum.argmax()] == pytest.approx(hz, abs=0.4)
    assert x.max() - x.min() > 150.0
    script = s.glove_script(PERIOD)
    assert max(max(p) for p in script) < 30  # no pressing


def test_stand_stays_near_home() -> None:
    s = GestureSchedule((Segment("stand", 0.0, 5.0, amplitude=5.0),), seed=1)
    tips = np.stack([s.fingertips_table(t) for t in np.arange(0, 5, 0.05)])
    assert np.ptp(tips, axis=0).max() < 25.0


def test_motion_is_continuous() -> None:
    """No jumps anywhere, segment joints included: under 30 mm per 10 ms frame (3 m/s)."""
    s = GestureSchedule.generate(4, 40.0)
    tips = np.stack([s.fingertips_table(t) for t in np.arange(0, 40, 0.01)])
    assert np.linalg.norm(np.diff(tips, axis=0), axis=2).max() < 30.0


def test_world_frame_and_table_markers() -> None:
    hand = SimHand(GestureSchedule.generate(2, 10.0), noise_mm=0.0, occlusion_rate_hz=0.0)
    obs = hand.observation(3.0, 300)
    assert obs.visible == (True,) * 5
    assert obs.table_markers is not None
    calibrated = TableFrame.from_markers(*obs.table_markers)
    np.testing.assert_allclose(calibrated.matrix, SIM_TABLE.matrix, atol=1e-9)
    np.testing.assert_allclose(calibrated.to_table(obs.world), hand.truth_table(3.0), atol=1e-6)


def test_noise_level() -> None:
    hand = SimHand(GestureSchedule.generate(2, 10.0), noise_mm=0.5, occlusion_rate_hz=0.0)
    err = np.stack([hand.observation(k / 100, k).world - hand.truth(k / 100) for k in range(500)])
    assert err.std() == pytest.approx(0.5, rel=0.1)


def test_occlusions_at_the_configured_rate() -> None:
    rate, (lo, hi) = 0.5, (0.02, 0.3)
    hand = SimHand(
        GestureSchedule.generate(0, 60.0), 9, occlusion_rate_hz=rate, occlusion_s=(lo, hi)
    )
    until = 2000.0
    starts = 0
    hidden_s = 0.0
    for k in range(5):
        occ = hand.occlusions(k, until)
        starts += len(occ)
        hidden_s += sum(e - s for s, e in occ)
        assert all(lo <= e - s <= hi for s, e in occ)
    per_visible_second = starts / (5 * until - hidden_s)
    assert per_visible_second == pytest.approx(rate, rel=0.1)
    # visible() agrees with the intervals, and occluded markers read zeros.
    s0, e0 = hand.occlusions(0, until)[0]
    t = (s0 + e0) / 2
    assert not hand.visible(t)[0]
    obs = hand.observation(t, 1)
    assert not obs.visible[0] and obs.world[0].tolist() == [0.0, 0.0, 0.0]
    assert hand.visible(e0 + 1e-6)[0] or hand.occlusions(0, until)[1][0] <= e0 + 1e-6


def test_glove_script_plays_in_the_emulator() -> None:
    script = GestureSchedule.generate(3, 5.0).glove_script()
    assert all(len(p) == 5 and all(0 <= v <= 255 for v in p) for p in script)
    GloveEmulator(script)  # validates every message
