"""Online GEP: incremental frames, warm-started search, budgets, state fields, zeros."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hrc.errors import ConfigError
from hrc.gep import OnlineParser, builtin_grammar, parse, parse_grammar, prefix_log_probs
from hrc.gep.labels import viterbi_labels

GESTURES = parse_grammar(builtin_grammar("gestures"))


def _stream(labels: list[int], peak: float = 0.8) -> np.ndarray:
    y = np.full((len(labels), 3), (1 - peak) / 2)
    y[np.arange(len(labels)), labels] = peak
    return y


def test_warm_start_expands_nothing_while_the_best_holds() -> None:
    stand, wave = GESTURES.class_index("stand"), GESTURES.class_index("wave")
    y = _stream([stand] * 30 + [wave] * 30, peak=0.95)
    online = OnlineParser(GESTURES)
    idle = 0
    for row in y:
        s = online.push(row)
        idle += s.expansions == 0
        assert s.exact
    assert idle > 40  # most frames only update columns
    assert s.prefix == ("stand", "wave")
    assert s.segment == "wave" and 0.0 < s.segment_prob <= 1.0
    assert math.isclose(sum(s.next_probs), 1.0)
    assert s.next_symbol(GESTURES.classes)["stand"] > 0.99  # after a gesture: stand
    assert 0.0 < s.end_prob < 1.0  # "stand wave" is a sentence that may go on
    labels, ends = online.labels()
    assert labels == [stand] * 30 + [wave] * 30 and ends == [29, 59]


def test_reset_forgets() -> None:
    online = OnlineParser(GESTURES)
    for row in _stream([0] * 5):
        online.push(row)
    online.reset()
    assert online.frames == 0
    s = online.push([0.1, 0.8, 0.1])
    assert s.t == 0 and s.prefix == ("stand",)  # only stand may begin


def test_budget_makes_it_inexact_but_bounded() -> None:
    rng = np.random.default_rng(3)
    y = rng.dirichlet(np.ones(3), size=120)
    online = OnlineParser(GESTURES, max_nodes=64, max_expansions=4)
    states = [online.push(row) for row in y]
    assert max(s.nodes for s in states) <= 64 + 3
    assert max(s.expansions for s in states) <= 4
    assert not states[-1].exact
    assert states[-1].prefix  # still an answer


def test_complete_only_online() -> None:
    g = parse_grammar("S -> 'a' 'b' [1.0]")
    online = OnlineParser(g, complete_only=True)
    s = online.push([0.9, 0.1])
    assert s.prefix == () and s.log_prob == -math.inf and s.segment is None
    s = online.push([0.1, 0.9])
    assert s.prefix == ("a", "b")
    assert s.end_prob == 1.0 and s.next_probs[1] > 0.99  # nothing follows: b continues


def test_bad_rows() -> None:
    online = OnlineParser(GESTURES)
    with pytest.raises(ConfigError, match="3"):
        online.push([0.5, 0.5])
    with pytest.raises(ConfigError):
        online.push([0.5, math.nan, 0.5])
    with pytest.raises(ConfigError):
        OnlineParser(GESTURES, max_nodes=1)


def _scalar_columns(y: np.ndarray, prefix: list[int]) -> tuple[list[float], float]:
    """The recurrence frame by frame in plain floats (no prior)."""
    n_frames = y.shape[0]
    prev = [1.0] + [0.0] * n_frames  # eps: 1 at frame -1
    pre = 1.0
    for k in prefix:
        col = [0.0] * (n_frames + 1)
        for t in range(n_frames):
            col[t + 1] = y[t, k] * (col[t] + prev[t])
        pre = sum(prev[s] * y[s, k] for s in range(n_frames))
        prev = col
    return prev[1:], pre


@given(
    st.lists(st.lists(st.sampled_from([0.0, 0.1, 0.5, 0.9, 1.0]), min_size=2, max_size=2),
             min_size=1, max_size=8),
    st.lists(st.integers(0, 1), min_size=1, max_size=4),
)
def test_zero_probabilities_break_segments(rows: list[list[float]], prefix: list[int]) -> None:
    g = parse_grammar("S -> X S [0.5] | X [0.5]\nX -> '0' [0.5] | '1' [0.5]")
    y = np.asarray(rows)
    col, pre = prefix_log_probs(g, y, prefix)
    want, want_pre = _scalar_columns(y, prefix)
    with np.errstate(divide="ignore"):
        assert np.allclose(np.exp(col), want, atol=1e-12)
    assert math.isclose(math.exp(pre), want_pre, abs_tol=1e-12)


def test_viterbi_is_linear_and_matches_exhaustive() -> None:
    rng = np.random.default_rng(0)
    y = np.log(rng.dirichlet(np.ones(3), size=7))
    sentence = [0, 2, 1]
    labels, ends, score = viterbi_labels(y, sentence)
    best = -math.inf
    for a in range(1, 6):
        for b in range(a + 1, 7):
            s = y[:a, 0].sum() + y[a:b, 2].sum() + y[b:, 1].sum()
            best = max(best, s)
    assert math.isclose(score, best)
    assert labels[0] == 0 and labels[-1] == 1 and ends[-1] == 6
    with pytest.raises(ConfigError):
        viterbi_labels(y[:2], sentence)


def test_offline_on_the_gesture_grammar_is_exact() -> None:
    stand, grab = GESTURES.class_index("stand"), GESTURES.class_index("grab")
    y = _stream([stand] * 10 + [grab] * 10 + [stand] * 10, peak=0.95)
    r = parse(GESTURES, y, prior=True)
    assert r.sentence == ("stand", "grab", "stand") and r.exact
    # with a weak classifier the sum over segmentations buys extra short segments
    # (the references' known flicker): the sentence gets longer, never shorter
    r = parse(GESTURES, _stream([stand] * 10 + [grab] * 10 + [stand] * 10, peak=0.8), prior=True)
    assert len(r.sentence) >= 3 and r.sentence[:2] == ("stand", "grab")
