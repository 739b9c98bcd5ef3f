import itertools

import pytest
from hypothesis import given
from hypothesis import strategies as st

from hrc.errors import ConfigError
from hrc.robot.intent.decision import DecisionPolicy

DT = 0.01
WAVE = (0.02, 0.97, 0.01)
STAND = (0.98, 0.01, 0.01)


def feed_all(policy, samples, running=False):
    return [d for t, p in samples if (d := policy.feed(t, p, response_running=running))]


def test_triggers_after_min_time():
    pol = DecisionPolicy()
    out = feed_all(pol, [(k * DT, WAVE) for k in range(10)])
    assert len(out) == 1
    assert out[0].gesture == "wave" and out[0].t_s == pytest.approx(0.06)
    assert out[0].probs == WAVE and "wave" in out[0].reason
    assert pol.counters.triggers == 1 and pol.counters.steps == 10


def test_thesis_defect_percentage_would_fire():
    # The thesis fired at 1.5 % (1.5 > 0.9); we never do.
    assert float(f"{0.015:.2%}".strip("%")) > 0.9
    pol = DecisionPolicy(min_time_s=0.0)
    assert not feed_all(pol, [(k * DT, (0.975, 0.015, 0.01)) for k in range(100)])


def test_gap_resets_hold():
    pol = DecisionPolicy(max_gap_s=0.05)
    samples = [(0.0, WAVE), (0.04, WAVE), (0.2, WAVE), (0.24, WAVE), (0.26, WAVE)]
    out = feed_all(pol, samples)
    assert [d.t_s for d in out] == [0.26]
    assert pol.counters.gaps == 1


def test_dip_below_threshold_resets_hold():
    pol = DecisionPolicy(min_time_s=0.055)  # clear of float rounding at 10 ms steps
    samples = [(k * DT, STAND if k == 4 else WAVE) for k in range(15)]
    assert [d.t_s for d in feed_all(pol, samples)] == [pytest.approx(0.11)]


def test_refractory_and_running_block():
    pol = DecisionPolicy(refractory_s=1.0)
    assert feed_all(pol, [(k * DT, WAVE) for k in range(50)])[0].t_s == pytest.approx(0.06)
    assert pol.counters.suppressed_refractory > 0
    assert not feed_all(pol, [(2 + k * DT, WAVE) for k in range(50)], running=True)
    assert pol.counters.suppressed_running > 0
    # After the response, intent must be shown again for min_time_s.
    out = feed_all(pol, [(3 + k * DT, WAVE) for k in range(10)])
    assert [d.t_s for d in out] == [pytest.approx(3.06)]


@pytest.mark.parametrize(
    "kwargs",
    [{"threshold": 1.0}, {"threshold": 0.0}, {"rest_class": "sit"}, {"min_time_s": -1.0}],
)
def test_bad_config(kwargs):
    with pytest.raises(ConfigError):
        DecisionPolicy(**kwargs)


def test_wrong_prob_count():
    with pytest.raises(ValueError, match="3 classes"):
        DecisionPolicy().feed(0.0, (0.5, 0.5))


prob = st.floats(0.0, 1.0, allow_nan=False)
stream = st.lists(
    st.tuples(st.floats(0.001, 0.2), st.tuples(prob, prob, prob), st.booleans()),
    max_size=200,
)


def run_stream(pol, items):
    t, out = 0.0, []
    for dt, p, running in items:
        t += dt
        d = pol.feed(t, p, response_running=running)
        if d:
            out.append((d, p, running))
    return out


@given(stream, st.floats(0.5, 0.99))
def test_never_below_threshold(items, threshold):
    for d, p, _ in run_stream(DecisionPolicy(threshold, min_time_s=0.0), items):
        assert p[("stand", "wave", "grab").index(d.gesture)] > threshold
        assert d.gesture != "stand"


@given(stream, st.floats(0.0, 2.0))
def test_never_twice_within_refractory(items, refractory):
    out = run_stream(DecisionPolicy(0.5, min_time_s=0.0, refractory_s=refractory), items)
    for (a, _, _), (b, _, _) in itertools.pairwise(out):
        assert b.t_s - a.t_s >= refractory


@given(stream)
def test_never_while_running(items):
    for _, _, running in run_stream(DecisionPolicy(0.5, min_time_s=0.0), items):
        assert not running
