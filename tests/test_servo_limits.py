"""Safety limiter and smooth_move: every output is finite and within limits."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hrc.errors import ConfigError
from hrc.robot.servo.limits import Clamp, JointLimits, SafetyLimiter, smooth_move

DT = 0.004
LIM = JointLimits()
LO, HI = LIM.lower_array(), LIM.upper_array()
V_TICK = LIM.max_speed * DT
A_TICK = LIM.max_accel * DT * DT
EPS = 1e-9


def check_stream(start: np.ndarray, out: np.ndarray) -> None:
    assert np.all(np.isfinite(out))
    assert np.all(out >= LO - EPS) and np.all(out <= HI + EPS)
    q = np.vstack([start[None, :], start[None, :], out])  # starts at rest
    steps = np.diff(q, axis=0)
    assert np.all(np.abs(steps) <= V_TICK + EPS)
    assert np.all(np.abs(np.diff(steps, axis=0)) <= A_TICK + EPS)


special = st.sampled_from([math.nan, math.inf, -math.inf, 1e9, -1e9, 100.0, -100.0])
value = st.one_of(st.floats(-10, 10, allow_nan=False), special)
target = st.lists(value, min_size=6, max_size=6)


@st.composite
def stream(draw: st.DrawFn) -> list[list[float]]:
    # Steps held for a while, then jumps: a random walk of adversarial targets.
    out: list[list[float]] = []
    for _ in range(draw(st.integers(1, 12))):
        t = draw(target)
        out.extend([t] * draw(st.integers(1, 40)))
    return out


@settings(max_examples=60, deadline=None)
@given(
    start=st.lists(st.floats(-7, 7, allow_nan=False), min_size=6, max_size=6),
    targets=stream(),
)
def test_adversarial_streams_stay_within_limits(start: list[float], targets: list[list[float]]):
    lim = SafetyLimiter(LIM, DT, np.array(start))
    q0 = lim.q
    out = np.array([lim.apply(np.array(t)) for t in targets])
    check_stream(q0, out)


def test_braking_before_a_limit_at_full_speed():
    lim = SafetyLimiter(LIM, DT, np.zeros(6))
    out = np.array([lim.apply(np.full(6, 1e3)) for _ in range(3000)])
    check_stream(np.zeros(6), out)
    assert np.allclose(out[-1], HI)  # it reaches the limit and rests there
    assert lim.at_rest


def test_feasible_trajectory_passes_unchanged():
    t = np.arange(500) * DT
    # Starts at rest; peak 0.94 rad/s and 3 rad/s², inside the limits.
    traj = (0.3 * (1 - np.cos(2 * np.pi * 0.5 * t)) - 0.5)[:, None] * np.ones(6)
    lim = SafetyLimiter(LIM, DT, traj[0])
    out = np.array([lim.apply(r) for r in traj])
    assert lim.counts == type(lim.counts)()
    assert np.array_equal(out, traj)


def test_non_finite_holds_and_flags():
    lim = SafetyLimiter(LIM, DT, np.zeros(6))
    lim.apply(np.full(6, 0.0001))
    held = lim.apply(np.array([math.nan, 0, 0, 0, 0, 0]))
    assert lim.last_flags & Clamp.NON_FINITE
    assert np.all(np.isfinite(held))
    assert lim.counts.non_finite == 1
    for _ in range(5):
        lim.apply(None)
    assert lim.at_rest


def test_position_clamp_flagged():
    lim = SafetyLimiter(LIM, DT, np.zeros(6))
    lim.apply(np.array([0, 0, 1.0, 0, 0, 0]))  # J3 max is 0.19198
    assert lim.last_flags & Clamp.POSITION


def test_gripper_range_and_nan():
    lim = SafetyLimiter(LIM, DT, np.zeros(6), initial_gripper=100.0)
    assert lim.gripper(900.0) == 850.0
    assert lim.gripper(math.nan) == 850.0
    assert lim.gripper(-5.0) == 0.0


def test_limits_validation():
    with pytest.raises(ConfigError):
        JointLimits(lower=(0.0,) * 5)
    with pytest.raises(ConfigError):
        JointLimits(max_speed=0.0)
    with pytest.raises(ConfigError):
        JointLimits(gripper_min=900.0)
    with pytest.raises(ConfigError):
        SafetyLimiter(LIM, DT, np.full(6, math.nan))


@settings(max_examples=60, deadline=None)
@given(
    a=st.lists(st.floats(-7, 7, allow_nan=False), min_size=6, max_size=6),
    b=st.lists(st.floats(-7, 7, allow_nan=False), min_size=6, max_size=6),
)
def test_smooth_move_within_limits(a: list[float], b: list[float]):
    start = np.clip(np.array(a), LO, HI)
    end = np.clip(np.array(b), LO, HI)
    path = smooth_move(start, end, LIM, DT)
    if np.array_equal(start, end):
        assert path.shape == (0, 6)
        return
    full = np.vstack([start, path, path[-1:]])  # rest before and after
    check_stream(start, full[1:])
    assert np.array_equal(path[-1], end)
    # The limiter leaves a smooth move alone.
    lim = SafetyLimiter(LIM, DT, start)
    for r in path:
        lim.apply(r)
    assert lim.counts.velocity == lim.counts.acceleration == lim.counts.position == 0


def test_smooth_move_is_near_minimum_time():
    path = smooth_move(np.zeros(6), np.full(6, 1.0), LIM, DT)
    v, a = LIM.max_speed, LIM.max_accel
    t_min = 1.0 / v + v / a
    assert t_min <= len(path) * DT <= t_min / 0.9 + 2 * DT
