"""Occlusion filling: our filler's rules, the thesis' method reproduced, and the comparison."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hrc.mocap.occlusion import (
    FillError,
    HoldFiller,
    OcclusionFiller,
    ThesisFiller,
    fill_error_report,
)
from hrc.mocap.sim import SIM_TABLE, GestureSchedule, SimHand
from hrc.wire.constants import MarkerState

SEEN, EXTRA, LOST = MarkerState.SEEN, MarkerState.EXTRAPOLATED, MarkerState.LOST
ALL = (True,) * 5
RATE = 100.0


def _ns(t: float) -> int:
    return round(t * 1e9)


def _hand(offset: np.ndarray) -> np.ndarray:
    """Five fingertips spread along x, moved by ``offset``."""
    return np.array([[40.0 * k, 0.0, 0.0] for k in range(5)]) + offset


def test_never_seen_is_lost_at_zero() -> None:
    for filler in (OcclusionFiller(), HoldFiller(), ThesisFiller()):
        pos, states = filler.fill(0, np.full((5, 3), 123.0), (False, True, True, True, True))
        assert states == (LOST, SEEN, SEEN, SEEN, SEEN)
        assert pos[0].tolist() == [0.0, 0.0, 0.0]
        assert pos[1].tolist() == [123.0] * 3


def test_line_extrapolation_then_lost_hold() -> None:
    """Without donors (whole hand hidden), a constant velocity is followed to the horizon."""
    filler = OcclusionFiller(horizon_s=0.1, damping_s=None, pattern=False)
    v = np.array([500.0, -200.0, 50.0])  # mm/s
    hidden = (False,) * 5
    for k in range(10):
        filler.fill(_ns(k / RATE), _hand(v * k / RATE), ALL)
    t_last = 9 / RATE
    for k in range(10, 30):
        t = k / RATE
        pos, states = filler.fill(_ns(t), np.zeros((5, 3)), hidden)
        dt = t - t_last
        if dt <= 0.1 + 1e-9:
            assert states == (EXTRA,) * 5
            np.testing.assert_allclose(pos, _hand(v * t), atol=1e-6)
        else:
            assert states == (LOST,) * 5  # held where the horizon left it
            np.testing.assert_allclose(pos, _hand(v * (t_last + 0.1)), atol=1e-6)


def test_damping_bounds_the_overshoot() -> None:
    damped = OcclusionFiller(damping_s=0.1, pattern=False)
    v = np.array([1000.0, 0.0, 0.0])
    for k in range(5):
        damped.fill(_ns(k / RATE), _hand(v * k / RATE), ALL)
    pos, _ = damped.fill(_ns(0.14), np.zeros((5, 3)), (False,) * 5)
    travel = pos[0, 0] - 40.0 * 0 - v[0] * 0.04
    assert 0 < travel < 1000.0 * 0.1  # less than the undamped 100 mm
    np.testing.assert_allclose(travel, 1000.0 * 0.1 * (1 - np.exp(-1.0)), rtol=1e-6)


def test_pattern_fill_follows_the_other_fingers() -> None:
    """A hand moving rigidly: the occluded fingertip moves as the visible ones do, exactly."""
    filler = OcclusionFiller()
    path = [
        np.array([300.0 * np.sin(3 * t), 100.0 * t, 20.0 * np.cos(5 * t)])
        for t in np.arange(40) / RATE
    ]
    for k in range(20):
        filler.fill(_ns(k / RATE), _hand(path[k]), ALL)
    for k in range(20, 30):
        pos, states = filler.fill(_ns(k / RATE), _hand(path[k]), (True, True, False, True, True))
        assert states[2] == EXTRA
        np.testing.assert_allclose(pos[2], _hand(path[k])[2], atol=1e-9)


def test_reappearing_marker_is_seen_and_history_restarts() -> None:
    filler = OcclusionFiller(pattern=False)
    for k in range(5):
        filler.fill(_ns(k / RATE), _hand(np.array([10.0 * k, 0, 0])), ALL)
    filler.fill(_ns(0.5), np.zeros((5, 3)), (False,) * 5)  # beyond the horizon: LOST
    pos, states = filler.fill(_ns(0.6), _hand(np.zeros(3)), ALL)
    assert states == (SEEN,) * 5
    # One sighting after a long gap: the next gap holds it rather than using stale samples.
    pos, states = filler.fill(_ns(0.61), np.zeros((5, 3)), (False,) * 5)
    np.testing.assert_allclose(pos, _hand(np.zeros(3)))


def test_hold_filler() -> None:
    filler = HoldFiller(horizon_s=0.05)
    filler.fill(0, _hand(np.ones(3)), ALL)
    for t, state in ((0.03, EXTRA), (0.05, EXTRA), (0.06, LOST)):
        pos, states = filler.fill(_ns(t), np.zeros((5, 3)), (False,) * 5)
        assert states == (state,) * 5
        np.testing.assert_allclose(pos, _hand(np.ones(3)))


def _thesis_reference(frames: list[tuple[list[float], bool]]) -> list[list[float]]:
    """Source Code 2's record logic for one marker, transcribed line by line (lists and all)."""
    record: list[list[float]] = [[], [], []]
    out = []
    for measured, occluded in frames:
        if occluded:
            if len(record[0]) == 0:
                position = [0.0, 0.0, 0.0]
            else:
                avg_vel_temp = (
                    sum(np.diff(np.array(record[0]))) / len(record[0]),
                    sum(np.diff(np.array(record[1]))) / len(record[0]),
                    sum(np.diff(np.array(record[2]))) / len(record[0]),
                )
                avg_vel = [v if v >= 1 else 0 for v in avg_vel_temp]
                position = [record[i][-1] + avg_vel[i] for i in range(3)]
        else:
            position = list(measured)
        if len(record[0]) == 0:
            for i in range(3):
                record[i].append(position[i])
                record[i].append(position[i])
        elif len(record[0]) == 15:
            record[0].pop(0)
            record[0].pop(1)
            record[0].pop(2)
            for i in range(3):
                record[i].append(position[i])
        else:
            for i in range(3):
                record[i].append(position[i])
        out.append(position)
    return out


@settings(max_examples=60)
@given(
    st.lists(
        st.tuples(st.lists(st.floats(-2000, 2000), min_size=3, max_size=3), st.booleans()),
        min_size=1,
        max_size=80,
    )
)
def test_thesis_filler_matches_the_transcription(frames: list[tuple[list[float], bool]]) -> None:
    filler = ThesisFiller()
    expected = _thesis_reference(frames)
    for (measured, occluded), want in zip(frames, expected, strict=True):
        p = np.zeros((5, 3))
        p[0] = measured
        got, _states = filler.fill(0, p, (not occluded, True, True, True, True))
        np.testing.assert_allclose(got[0], want, rtol=1e-9, atol=1e-6)


def test_thesis_defects_reproduced() -> None:
    """Negative velocities vanish; y and z average over the whole session (only x is trimmed)."""
    filler = ThesisFiller()
    hidden = (False,) + (True,) * 4
    for k in range(40):  # moving -x and +y at 5 mm per read
        filler.fill(0, _hand(np.array([-5.0 * k, 5.0 * k, 0.0])), ALL)
    pos, states = filler.fill(0, np.zeros((5, 3)), hidden)
    assert states[0] == EXTRA
    last = _hand(np.array([-5.0 * 39, 5.0 * 39, 0.0]))[0]
    assert pos[0, 0] == last[0]  # the -x motion is zeroed: it stays put
    # y: (last - first ever) / len(x record), not the recent 5 mm per read.
    assert pos[0, 1] > last[1] + 5.0


# -- the comparison on synthetic hands (docs/mocap.md) ---------------------------------


def _sim_run(seed: int, duration_s: float, **kw: float) -> dict[str, FillError]:
    hand = SimHand(GestureSchedule.generate(seed, duration_s), seed, **kw)  # type: ignore[arg-type]
    n = int(duration_s * RATE)
    obs = [hand.observation(k / RATE, k + 1) for k in range(n)]
    truth = np.stack([hand.truth(k / RATE) for k in range(n)])
    fillers = {
        "ours": OcclusionFiller(),
        "own_track": OcclusionFiller(pattern=False),
        "hold": HoldFiller(),
        "thesis": ThesisFiller(),
    }
    return fill_error_report(obs, truth, fillers, table=SIM_TABLE)


@pytest.mark.parametrize("seed", [0, 1])
def test_ours_beats_hold_and_thesis_on_realistic_motion(seed: int) -> None:
    r = _sim_run(seed, 40.0)
    assert r["ours"].n > 300  # enough occluded marker-frames to mean something
    assert {e.n for e in r.values()} == {r["ours"].n}  # every filler scored on the same frames
    # Measured ~6.6 / 23 / 37 / 134 mm RMS (docs/mocap.md); margins leave room for seeds.
    assert r["ours"].rms_mm < 0.5 * r["hold"].rms_mm
    assert r["ours"].rms_mm < 0.2 * r["thesis"].rms_mm
    assert r["ours"].p95_mm < r["hold"].p95_mm
    # Without other fingertips to follow, the line fit still beats holding.
    assert r["own_track"].rms_mm < 0.8 * r["hold"].rms_mm
    assert r["ours"].rms_all_mm < r["hold"].rms_all_mm < r["thesis"].rms_all_mm


def test_report_shape_checked() -> None:
    hand = SimHand(GestureSchedule.generate(0, 1.0))
    obs = [hand.observation(k / RATE, k) for k in range(10)]
    with pytest.raises(ValueError, match="truth must be"):
        fill_error_report(obs, np.zeros((9, 5, 3)), {"hold": HoldFiller()})
    assert set(FillError(1.0, 2.0, 3.0, 4, 5.0, 6).as_dict()) == {
        "rms_mm",
        "p95_mm",
        "max_mm",
        "n",
        "rms_all_mm",
        "n_all",
    }
