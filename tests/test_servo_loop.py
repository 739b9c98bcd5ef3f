"""ServoLoop on the sim arm: limits, one command per deadline, no burst after a stall."""

from __future__ import annotations

import gc
import threading
import time

import numpy as np
import pytest

from hrc.errors import ConfigError
from hrc.robot.arm.sim import SimArm
from hrc.robot.servo.limits import JointLimits
from hrc.robot.servo.loop import GripperPolicy, ServoLoop, thesis_loop
from hrc.robot.servo.stats import ServoStats

P = 4_000_000
LIM = JointLimits()


class FakeClock:
    """Wakes exactly at each deadline plus ``wake_ns``; ``jump`` simulates a stall."""

    def __init__(self, wake_ns: int = 20_000) -> None:
        self.t = 1_000_000_000
        self.wake_ns = wake_ns

    def now_ns(self) -> int:
        return self.t

    def sleep_until(self, deadline_ns: int) -> None:
        self.t = max(self.t, deadline_ns) + self.wake_ns

    def jump(self, ns: int) -> None:
        self.t += ns


class StallingArm(SimArm):
    """Stalls the (fake) clock on chosen servo commands."""

    def __init__(self, fake: FakeClock, stalls: dict[int, int], **kw: object) -> None:
        super().__init__(clock=fake.now_ns, **kw)  # type: ignore[arg-type]
        self.fake = fake
        self.stalls = stalls

    def servo_j(self, q):  # type: ignore[no-untyped-def]
        n = sum(c.kind == "servo" for c in self.commands)
        rtt = super().servo_j(q)
        self.fake.jump(self.stalls.get(n, 0))
        return rtt


def ramp(n: int, start: float = 0.0, speed: float = 0.5) -> np.ndarray:
    t = np.arange(n) * P / 1e9
    tau = 0.5  # accelerate from rest over tau: nothing gets clamped
    q = start + speed * np.where(t < tau, t * t / (2 * tau), t - tau / 2)
    traj = np.zeros((n, 7))
    traj[:, 0] = q
    traj[:, 6] = np.where(t > 0.5 * t[-1], 600.0, 100.0)
    return traj


def windows(times: np.ndarray, t0: int) -> np.ndarray:
    return (times - t0) // P


def test_fake_clock_one_command_per_deadline_and_limits():
    fake = FakeClock()
    arm = StallingArm(fake, {}, q0=[0.0] * 6 + [100.0])
    stats = ServoStats()
    loop = ServoLoop(arm, LIM, P, stats, clock=fake)
    traj = ramp(300)
    res = loop.run_trajectory(traj, stop_event=threading.Event())
    assert res.rows_sent == 300 and res.stalls == 0 and res.arm_error == 0
    t = arm.servo_times_ns()
    w = windows(t, res.t0_ns)
    assert np.all(np.diff(w) == 1)  # exactly one command per period window
    q = arm.servo_targets()
    assert np.all(np.abs(np.diff(q, axis=0)) <= LIM.max_speed * P / 1e9 + 1e-9)
    assert np.allclose(q[: len(traj)], traj[:, :6])
    assert all(c.accepted for c in arm.commands)
    # Gripper: one change in the trajectory, sent once.
    assert [c.values[0] for c in arm.commands if c.kind == "gripper"] == [600.0]


def test_stall_pauses_the_motion_without_a_burst():
    fake = FakeClock()
    # On the 50th command the clock jumps 5.5 periods: ticks are missed.
    arm = StallingArm(fake, {50: int(5.5 * P)}, q0=[0.0] * 7)
    stats = ServoStats()
    loop = ServoLoop(arm, LIM, P, stats, clock=fake)
    traj = ramp(200)
    res = loop.run_trajectory(traj, stop_event=threading.Event())
    assert res.stalls == 1 and res.skipped_ticks == 5
    t = arm.servo_times_ns()
    w = windows(t, res.t0_ns)
    assert np.all(np.diff(w) >= 1)  # never two commands in one window
    gaps = np.diff(t)
    assert gaps.min() >= P - 1  # no burst: commands are a period apart or more
    # Trajectory advanced by one row across the stall: every row sent in order.
    q = arm.servo_targets()
    assert np.allclose(q[:200], traj[:, :6])
    assert res.rows_sent == 200
    # The grid is kept: all commands stay at the same phase of the period.
    phase = (t - t[0]) % P
    assert np.all(phase == 0)


def test_approach_is_smooth_and_limits_hold():
    fake = FakeClock()
    arm = StallingArm(fake, {}, q0=[0.0] * 7)
    loop = ServoLoop(arm, LIM, P, clock=fake)
    traj = np.tile(np.array([1.0, -0.5, -1.0, 0.5, 0.3, -2.0, 0.0]), (10, 1))
    res = loop.run_trajectory(traj, stop_event=threading.Event())
    assert res.approach_ticks > 0 and res.arm_error == 0
    q = arm.servo_targets()
    assert np.allclose(q[-1], traj[0, :6])
    assert all(c.accepted for c in arm.commands)


def test_adversarial_trajectory_never_faults_the_arm():
    fake = FakeClock()
    arm = StallingArm(fake, {}, q0=[0.0] * 7)
    loop = ServoLoop(arm, LIM, P, clock=fake)
    rng = np.random.default_rng(3)
    traj = rng.uniform(-10, 10, (200, 7))
    traj[::7] = np.nan
    traj[0] = 0.0
    res = loop.run_trajectory(traj, stop_event=threading.Event())
    assert res.arm_error == 0
    assert all(c.accepted for c in arm.commands)
    assert loop.limiter is not None and loop.limiter.counts.non_finite > 0


def test_stop_event_brakes_and_returns():
    fake = FakeClock()
    arm = StallingArm(fake, {}, q0=[0.0] * 7)
    ev = threading.Event()
    ev.set()
    res = ServoLoop(arm, LIM, P, clock=fake).run_trajectory(ramp(100), stop_event=ev)
    assert res.stopped and res.rows_sent == 0


def test_arm_error_ends_the_run():
    fake = FakeClock()
    arm = StallingArm(fake, {}, q0=[0.0] * 7, limits=JointLimits(max_speed=0.1))
    loop = ServoLoop(arm, LIM, P, clock=fake)  # loop allows more than the arm
    res = loop.run_trajectory(ramp(300, speed=3.0), stop_event=threading.Event())
    assert res.arm_error != 0
    assert res.rows_sent < 300


def test_gripper_rate_limited():
    fake = FakeClock()
    arm = StallingArm(fake, {}, q0=[0.0] * 7)
    traj = np.zeros((250, 7))
    traj[:, 6] = np.arange(250) * 3.0  # changes every tick
    loop = ServoLoop(arm, LIM, P, clock=fake, gripper=GripperPolicy(1.0, 100_000_000))
    loop.run_trajectory(traj, stop_event=threading.Event())
    g = [c for c in arm.commands if c.kind == "gripper"]
    assert 8 <= len(g) <= 12  # ~1 s at most 10 Hz
    assert np.all(np.diff([c.t_ns for c in g]) >= 100_000_000)
    assert g[-1].values[0] == traj[-1, 6]  # the final target is always delivered


def test_bad_trajectory_shape():
    with pytest.raises(ConfigError):
        ServoLoop(SimArm(), LIM).run_trajectory(np.zeros((5, 6)), stop_event=threading.Event())


def test_real_clock_duration_and_gc_restored():
    arm = SimArm(q0=[0.0] * 7)
    stats = ServoStats()
    loop = ServoLoop(arm, LIM, P, stats)
    traj = ramp(100)
    assert gc.isenabled()
    t = time.monotonic()
    res = loop.run_trajectory(traj, stop_event=threading.Event())
    wall = time.monotonic() - t
    assert gc.isenabled()
    assert res.rows_sent == 100
    assert 0.35 < wall < 3.0  # ~0.4 s nominal; loose: shared machines stall
    times = arm.servo_times_ns()
    w = windows(times, res.t0_ns)
    # A preemption between the wake-up and the arm's timestamp can move one
    # command into the next window; a burst would put many there.
    assert np.bincount(w - w.min()).max() <= 2
    assert len(times) <= w.max() - w.min() + 2
    assert stats.snapshot()["ticks"] == len(times)


def test_thesis_loop_runs():
    arm = SimArm(q0=[0.0] * 7)
    traj = ramp(20)
    t = time.monotonic()
    thesis_loop(arm, traj)
    assert time.monotonic() - t >= 20 * 0.004 * 0.9
    assert len(arm.commands) == 20


def test_a_run_reports_the_pose_it_ended_at():
    arm = SimArm(q0=[0.0] * 7)
    traj = np.zeros((50, 7))
    traj[:, 0] = np.linspace(0.0, 0.05, 50)
    traj[:, 6] = 300.0
    res = ServoLoop(arm, JointLimits()).run_trajectory(traj, stop_event=threading.Event())
    assert res.final_q == tuple(arm.joints())
    assert res.final_q[0] == pytest.approx(0.05, abs=1e-9)
