"""The GEP decoder (hrc.robot.intent.gep_decoder): grammar-decoded triggers with the
threshold policy's interface, checked on scripted probability streams against the
threshold policy, under hypothesis, and on the daemon's evaluation path."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hrc.errors import ConfigError
from hrc.gep import parse_grammar
from hrc.learn.evaluate import evaluate
from hrc.learn.sequences import LabelledSequence
from hrc.robot.intent.build import save_model
from hrc.robot.intent.decision import Decision, DecisionPolicy
from hrc.robot.intent.features import N_FEATURES
from hrc.robot.intent.gep_decoder import (
    GepConfig,
    GepDecoder,
    allowed_after,
    grammar_for,
    make_decoder,
)
from hrc.robot.intent.model_spec import ModelSpec

HZ = 87.0
DT = 1.0 / HZ
CLASSES = ("stand", "wave", "grab")
CLEAR = {"stand": (0.96, 0.02, 0.02), "wave": (0.03, 0.94, 0.03), "grab": (0.03, 0.03, 0.94)}


def stream(spans: list[tuple[str, float]]) -> list[tuple[float, tuple[float, ...]]]:
    """(t, probs) at glove rate: each span is (class, seconds) of clear probabilities."""
    out: list[tuple[float, tuple[float, ...]]] = []
    t = 0.0
    for cls, dur in spans:
        for _ in range(round(dur * HZ)):
            out.append((t, CLEAR[cls]))
            t += DT
    return out


def run(
    decoder: GepDecoder | DecisionPolicy,
    frames: list[tuple[float, tuple[float, ...]]],
    running: set[int] | None = None,
) -> list[Decision]:
    got = []
    for i, (t, p) in enumerate(frames):
        d = decoder.feed(t, p, response_running=bool(running and i in running))
        if d is not None:
            got.append(d)
    return got


def test_one_clear_gesture_one_trigger_after_the_hold() -> None:
    frames = stream([("stand", 1.0), ("wave", 1.0), ("stand", 1.0)])
    dec = GepDecoder()
    got = run(dec, frames)
    assert [d.gesture for d in got] == ["wave"]
    # Committed within the hold plus a few frames of grammar evidence.
    assert 0.06 <= got[0].t_s - 1.0 < 0.06 + 5 * DT
    assert "parse [stand wave]" in got[0].reason
    assert dec.counters.triggers == 1
    assert dec.state is not None and dec.state.prefix[0] == "stand"
    assert math.isclose(sum(dec.posterior), 1.0)


def test_long_gesture_one_response_where_the_threshold_repeats() -> None:
    frames = stream([("stand", 1.0), ("grab", 3.5), ("stand", 1.0)])
    gep = run(GepDecoder(), frames)
    thr = run(DecisionPolicy(0.75), frames)
    assert [d.gesture for d in gep] == ["grab"]
    assert len(thr) >= 3  # the threshold policy fires again after every refractory second
    assert all(d.gesture == "grab" for d in thr)


def test_two_gestures_with_a_stand_between_both_trigger() -> None:
    frames = stream([("stand", 1.0), ("wave", 1.0), ("stand", 1.2), ("grab", 1.0), ("stand", 1)])
    assert [d.gesture for d in run(GepDecoder(), frames)] == ["wave", "grab"]


def test_ungrammatical_flicker_is_suppressed() -> None:
    """A grab flicker inside a wave, without the stand the grammar needs between two
    gestures (short refractory, so only the grammar can stop it)."""
    frames = stream([("stand", 1.0), ("wave", 0.6), ("grab", 0.15), ("wave", 0.5), ("stand", 1)])
    gep = GepDecoder(refractory_s=0.1)
    assert [d.gesture for d in run(gep, frames)] == ["wave"]
    assert "grab" in [d.gesture for d in run(DecisionPolicy(0.75, refractory_s=0.1), frames)]
    assert gep.counters.suppressed_open >= 1


def test_a_grammar_without_grab_never_commits_grab(tmp_path: Path) -> None:
    g = tmp_path / "wave_only.pcfg"
    g.write_text(
        "%classes stand wave grab\nS -> C [1.0]\nC -> C 'wave' 'stand' [0.5] | 'stand' [0.5]\n",
        encoding="utf-8",
    )
    # grab must appear in the classes but in no rule: parse_grammar only needs
    # the terminals to be classes; here the model's classes come from the caller.
    dec = GepDecoder(grammar_for(str(g), CLASSES))
    frames = stream([("stand", 1.0), ("grab", 1.0), ("stand", 1.0), ("wave", 1.0), ("stand", 1)])
    assert [d.gesture for d in run(dec, frames)] == ["wave"]
    assert 2 not in allowed_after(dec.grammar, (0,))


def test_gap_restarts_the_hold_and_the_parse() -> None:
    dec = GepDecoder(min_time_s=0.1)
    frames = stream([("stand", 1.0), ("wave", 0.08)])
    t_gap = frames[-1][0] + 0.5
    after = [(t_gap + i * DT, CLEAR["wave"]) for i in range(5)]  # 46 ms < hold
    assert run(dec, frames + after) == []
    assert dec.counters.gaps == 1
    # The parse was restarted at the gap: it holds only the frames after it.
    assert dec.parser.frames == len(after)
    # Time going backwards is a gap too.
    assert dec.feed(0.0, CLEAR["wave"]) is None
    assert dec.counters.gaps == 2


def test_running_response_and_refractory_block_then_intent_must_be_shown_again() -> None:
    frames = stream([("stand", 1.0), ("wave", 1.0), ("stand", 1.0)])
    busy = {i for i, (t, _) in enumerate(frames) if t < 1.5}
    dec = GepDecoder()
    got = run(dec, frames, running=busy)
    assert dec.counters.suppressed_running >= 1
    assert [d.gesture for d in got] == ["wave"]
    assert got[0].t_s >= 1.5  # the hold seen while blocked was discarded
    assert "for 69 ms" in got[0].reason or "for 7" in got[0].reason
    dec2 = GepDecoder(refractory_s=5.0)
    frames2 = stream([("stand", 1.0), ("wave", 1.0), ("stand", 1.0), ("grab", 1.0), ("stand", 1)])
    assert [d.gesture for d in run(dec2, frames2)] == ["wave"]
    assert dec2.counters.suppressed_refractory >= 1


def test_reset_keeps_refractory_and_the_open_episode() -> None:
    dec = GepDecoder()
    frames = stream([("stand", 1.0), ("wave", 0.5)])
    assert len(run(dec, frames)) == 1
    dec.reset()
    t0 = frames[-1][0] + DT
    more = [(t0 + i * DT, CLEAR["wave"]) for i in range(40)]
    assert run(dec, more) == []  # the same wave, still going: no second response


def test_cost_is_bounded_over_a_long_stream() -> None:
    """Safe-point restarts after rest; forced restarts without it; one response each."""
    cycle = [("stand", 2.0), ("wave", 1.0), ("stand", 2.0), ("grab", 1.0)]
    frames = stream(cycle * 6 + [("stand", 2.0)])
    dec = GepDecoder(max_frames=400)
    peak = 0
    got = []
    for t, p in frames:
        d = dec.feed(t, p)
        peak = max(peak, dec.parser.frames)
        if d is not None:
            got.append(d.gesture)
    assert got == ["wave", "grab"] * 6
    assert dec.counters.resets >= 12
    # At most: the rest left after a restart, the gesture, then reset_rest_s of rest.
    assert peak <= (0.5 + 1.0 + 1.5) * HZ + 10
    long = GepDecoder(max_frames=100)
    got_long = run(long, stream([("stand", 0.5), ("grab", 4.0)]))
    assert [d.gesture for d in got_long] == ["grab"]
    assert long.counters.forced_resets >= 3
    assert long.parser.frames <= 100


def test_config_validation_and_interface() -> None:
    with pytest.raises(ConfigError):
        GepDecoder(commit_prob=0.3)
    with pytest.raises(ConfigError):
        GepDecoder(max_frames=3)
    with pytest.raises(ConfigError):
        GepDecoder(rest_class="sit")
    with pytest.raises(ConfigError):
        GepConfig(min_time_s=math.nan)
    g = parse_grammar("%classes a b\nS -> 'a' 'b' [1.0]\n")
    with pytest.raises(ConfigError, match="differ"):
        GepDecoder(g)
    with pytest.raises(ConfigError):
        grammar_for("/nonexistent/g.pcfg", CLASSES)
    with pytest.raises(ValueError, match="probabilities"):
        GepDecoder().feed(0.0, (0.5, 0.5))
    kw = {"threshold": 0.8, "min_time_s": 0.06, "refractory_s": 1.0, "classes": CLASSES}
    assert isinstance(make_decoder("gep", max_gap_s=0.1, **kw), GepDecoder)  # type: ignore[arg-type]
    assert isinstance(make_decoder("threshold", max_gap_s=0.1, **kw), DecisionPolicy)  # type: ignore[arg-type]
    with pytest.raises(ConfigError):
        make_decoder("magic", max_gap_s=0.1, **kw)  # type: ignore[arg-type]
    assert set(GepDecoder().counters.as_dict()) >= {"steps", "triggers", "gaps", "resets"}


def test_zero_probability_everywhere_commits_nothing() -> None:
    dec = GepDecoder()
    for i in range(20):
        assert dec.feed(i * DT, (0.0, 0.0, 0.0)) is None


probs_rows = st.lists(
    st.tuples(*(st.floats(0.0, 1.0, allow_nan=False) for _ in range(3))), min_size=1, max_size=6
)


@settings(max_examples=40, deadline=None)
@given(
    pieces=st.lists(
        st.tuples(
            st.integers(1, 40),  # frames of one piece
            st.sampled_from(["stand", "wave", "grab", "noise"]),
            st.floats(0.0, 0.3),  # jump before the piece (gaps when > 0.1)
            st.booleans(),  # response running during it
        ),
        min_size=1,
        max_size=12,
    ),
    noise=probs_rows,
)
def test_invariants_on_random_streams(
    pieces: list[tuple[int, str, float, bool]], noise: list[tuple[float, float, float]]
) -> None:
    dec = GepDecoder(max_frames=64)
    t, last_trigger = 0.0, -math.inf
    prev_t: float | None = None
    for n, kind, jump, busy in pieces:
        t += jump
        for i in range(n):
            row = noise[i % len(noise)] if kind == "noise" else CLEAR[kind]
            d = dec.feed(t, row, response_running=busy)
            gap = prev_t is not None and not 0 <= t - prev_t <= 0.1
            prev_t = t
            if d is not None:
                assert not busy
                assert not gap  # never on the frame that follows stale input
                assert d.gesture in ("wave", "grab")
                assert t - last_trigger >= 1.0
                assert dec.posterior[CLASSES.index(d.gesture)] >= 0.8
                last_trigger = t
            assert dec.parser.frames <= 64
            t += DT
    c = dec.counters
    assert c.steps == sum(p[0] for p in pieces)
    assert c.triggers <= c.steps


# ------------------------------------------------------------ the evaluation path

WAVE_F, GRAB_F = 15, 16


@pytest.fixture(scope="module")
def oracle(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The evaluation tests' oracle LSTM: p(wave) follows feature 15, p(grab) 16."""
    from tests.test_learn_evaluate import oracle_weights  # noqa: PLC0415

    p = tmp_path_factory.mktemp("m") / "oracle.onnx"
    save_model(p, oracle_weights(), ModelSpec(layers=(2,)))
    return p


def _seq(
    name: str,
    label: tuple[str, float, float],
    high: list[tuple[int, float, float]],
    duration: float,
) -> LabelledSequence:
    t = np.arange(0.0, duration, DT)
    lab = tuple(label[0] if label[1] <= x < label[2] else "stand" for x in t)
    feats = np.zeros((len(t), N_FEATURES), np.float32)
    for k, a, b in high:
        feats[(t >= a) & (t < b), k] = 10.0
    return LabelledSequence(name, feats, lab, t)


def test_evaluate_compares_the_decoders_on_the_daemon_path(oracle: Path) -> None:
    seqs = [
        _seq("g", ("grab", 1.0, 3.6), [(GRAB_F, 1.0, 3.6)], 4.5),
        # A wave with a grab flicker inside it: ungrammatical.
        _seq(
            "w",
            ("wave", 1.0, 2.0),
            [(WAVE_F, 1.0, 1.4), (GRAB_F, 1.4, 1.55), (WAVE_F, 1.55, 2.0)],
            3.0,
        ),
    ]
    thr = evaluate(oracle, seqs, decoder="threshold")
    gep = evaluate(oracle, seqs, decoder="gep")
    assert gep.decision["decoder"] == "gep" and "commit_prob" in gep.decision
    assert thr.decision["decoder"] == "threshold"
    assert sum(e.detected for e in gep.gestures) == 2
    kinds_gep = [t.kind for t in gep.triggers]
    kinds_thr = [t.kind for t in thr.triggers]
    assert kinds_gep == ["detection", "detection"]
    assert kinds_thr.count("repeat") >= 2  # the 2.6 s grab, and the flicker
    assert gep.frame_accuracy == thr.frame_accuracy  # same model outputs
