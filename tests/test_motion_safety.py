"""Motion safety of the servo path: for any trajectory, stop time, stall pattern and
arm error, every command sent to the arm is finite, inside the joint limits and
within the per-tick speed and acceleration limits; the arm is never commanded
while it is in error; and the time to stop (stop request, parent death, arm
error) is measured.

The properties drive the real ``ServoLoop`` and ``SafetyLimiter`` on a recording
sim arm with a fake clock (no sleeping); the process tests use the real servo
process and the xArm controller emulator.
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import wait_until
from hypothesis import given
from hypothesis import strategies as st

from hrc.robot.arm.sim import SimArm
from hrc.robot.arm.xarm import XArm, XArmSettings
from hrc.robot.servo.limits import JointLimits
from hrc.robot.servo.loop import ServoLoop
from hrc.robot.servo.process import ServoProcess, ServoProcessConfig
from hrc.xarm.emulator import EmulatorConfig, EmulatorThread
from hrc.xarm.sdk_ports import uds_files

ROOT = Path(__file__).resolve().parents[1]
P = 4_000_000
DT = P / 1e9
LIM = JointLimits()
LO, HI = LIM.lower_array(), LIM.upper_array()
V_TICK = LIM.max_speed * DT
A_TICK = LIM.max_accel * DT * DT
EPS = 1e-9
SERVO = 29
#: Ticks to brake from full speed at the acceleration limit (plus the tick the
#: stop is seen on and rounding).
BRAKE_TICKS = math.ceil(V_TICK / A_TICK) + 2


class FakeClock:
    def __init__(self) -> None:
        self.t = 1_000_000_000

    def now_ns(self) -> int:
        return self.t

    def sleep_until(self, deadline_ns: int) -> None:
        self.t = max(self.t, deadline_ns) + 10_000


class ScriptedArm(SimArm):
    """Records every command; on chosen servo commands stalls the clock, sets the
    stop event, or raises a controller error (as the xArm does between ticks)."""

    def __init__(
        self,
        fake: FakeClock,
        q0: np.ndarray,
        *,
        stalls: dict[int, int],
        stop_at: int | None,
        error_at: int | None,
        stop: threading.Event,
    ) -> None:
        super().__init__(q0=q0, clock=fake.now_ns)
        self.fake, self.stalls, self.stop_at, self.error_at, self.stop_event = (
            fake,
            stalls,
            stop_at,
            error_at,
            stop,
        )
        self.n = 0
        self.commanded_in_error = 0

    def servo_j(self, q):  # type: ignore[no-untyped-def]
        if self.error_code != 0:
            self.commanded_in_error += 1
        rtt = super().servo_j(q)
        self.n += 1
        self.fake.t += self.stalls.get(self.n, 0)
        if self.n == self.stop_at:
            self.stop_event.set()
        if self.n == self.error_at:
            self._fault(self.fake.t, 24, "injected C24")
        return rtt


def servo_rows(arm: SimArm) -> np.ndarray:
    return arm.servo_targets()


def check_commands(q0: np.ndarray, cmds: np.ndarray) -> None:
    """Finite, in range, |step| <= v*dt, |step change| <= a*dt^2 from rest at q0."""
    assert np.all(np.isfinite(cmds))
    assert np.all(cmds >= LO - EPS) and np.all(cmds <= HI + EPS)
    path = np.vstack([np.clip(q0[:6], LO, HI), cmds])
    steps = np.diff(path, axis=0)
    assert np.all(np.abs(steps) <= V_TICK + EPS)
    steps = np.vstack([np.zeros(6), steps])  # the arm starts at rest
    assert np.all(np.abs(np.diff(steps, axis=0)) <= A_TICK + EPS)


finite = st.floats(-10, 10, allow_nan=False)
hostile = st.floats(allow_nan=True, allow_infinity=True) | finite
poses = st.lists(st.floats(0, 1), min_size=7, max_size=7).map(
    lambda u: np.append(LO + np.array(u[:6]) * (HI - LO), u[6] * 850.0)
)


@st.composite
def trajectories(draw: st.DrawFn) -> np.ndarray:
    n = draw(st.integers(1, 40))
    if draw(st.booleans()):  # wild: anything at all in every cell
        rows = draw(st.lists(st.lists(hostile, min_size=7, max_size=7), min_size=n, max_size=n))
        return np.array(rows, dtype=np.float64)
    # a plausible path with occasional jumps and holes
    start = draw(poses)
    steps = np.array(
        draw(
            st.lists(
                st.lists(st.floats(-0.05, 0.05), min_size=7, max_size=7), min_size=n, max_size=n
            )
        )
    )
    traj = start + np.cumsum(steps, axis=0)
    for _ in range(draw(st.integers(0, 3))):
        i, j = draw(st.integers(0, n - 1)), draw(st.integers(0, 6))
        traj[i, j] = draw(hostile)
    return traj


@given(
    q0=poses,
    traj=trajectories(),
    stalls=st.dictionaries(st.integers(1, 200), st.integers(P, 20 * P), max_size=4),
    stop_at=st.none() | st.integers(1, 300),
    error_at=st.none() | st.integers(1, 300),
)
@pytest.mark.slow
def test_any_trajectory_stop_stall_or_error_keeps_every_command_safe(
    q0: np.ndarray,
    traj: np.ndarray,
    stalls: dict[int, int],
    stop_at: int | None,
    error_at: int | None,
) -> None:
    fake = FakeClock()
    stop = threading.Event()
    arm = ScriptedArm(fake, q0, stalls=stalls, stop_at=stop_at, error_at=error_at, stop=stop)
    loop = ServoLoop(arm, LIM, P, clock=fake)
    res = loop.run_trajectory(traj, stop_event=stop)
    cmds = servo_rows(arm)
    check_commands(q0, cmds)
    # The sim arm raises C23/C24 on any unsafe command: none reached it.
    assert all(f.message == "injected C24" for f in arm.errors)
    # An arm error ends the run on the tick it shows: nothing is sent into an error.
    assert arm.commanded_in_error == 0
    if error_at is not None and error_at <= len(cmds):
        assert res.arm_error == 24 and len(cmds) == error_at
    elif stop_at is not None and stop_at <= len(cmds):
        assert res.stopped
        # Braking to rest takes at most the ticks from full speed at a_max.
        assert len(cmds) - stop_at <= BRAKE_TICKS
        assert loop.limiter is not None and loop.limiter.at_rest
    # Gripper commands are in range, whatever the trajectory's gripper column held.
    grip = [c.values[0] for c in arm.commands if c.kind == "gripper"]
    assert all(LIM.gripper_min <= g <= LIM.gripper_max for g in grip)


def test_an_arm_in_error_is_not_commanded_by_a_new_trajectory() -> None:
    fake = FakeClock()
    stop = threading.Event()
    arm = ScriptedArm(fake, np.zeros(7), stalls={}, stop_at=None, error_at=None, stop=stop)
    arm._fault(fake.t, 24, "left over from the last run")
    loop = ServoLoop(arm, LIM, P, clock=fake)
    res = loop.run_trajectory(np.zeros((50, 7)) + 0.1, stop_event=stop)
    assert res.arm_error == 24 and res.rows_sent == 0
    assert arm.commanded_in_error == 0 and not arm.commands
    arm.recover()
    res = loop.run_trajectory(np.zeros((50, 7)) + 0.1, stop_event=stop)
    assert res.arm_error == 0 and res.rows_sent == 50


def full_speed(n: int) -> np.ndarray:
    """J1 at the speed limit after a feasible ramp (nothing clamped)."""
    v = LIM.max_speed * 0.99
    t = np.arange(n) * DT
    t_acc = v / (LIM.max_accel * 0.99)
    q = np.where(t < t_acc, 0.5 * v / t_acc * t * t, v * (t - t_acc / 2)) - 3.0
    traj = np.zeros((n, 7))
    traj[:, 0] = q
    return traj


def test_time_to_stop_from_full_speed() -> None:
    fake = FakeClock()
    stop = threading.Event()
    q0 = np.zeros(7)
    q0[0] = -3.0
    arm = ScriptedArm(fake, q0, stalls={}, stop_at=400, error_at=None, stop=stop)
    loop = ServoLoop(arm, LIM, P, clock=fake)
    res = loop.run_trajectory(full_speed(1000), stop_event=stop)
    cmds = servo_rows(arm)
    check_commands(q0, cmds)
    speed_at_stop = abs(cmds[399, 0] - cmds[398, 0]) / DT
    assert speed_at_stop > 0.95 * LIM.max_speed
    ticks = len(cmds) - 400
    print(
        f"stop request at {speed_at_stop:.2f} rad/s: at rest after {ticks} ticks "
        f"({ticks * DT * 1e3:.0f} ms), {np.degrees(cmds[-1, 0] - cmds[399, 0]):.1f} deg travelled"
    )
    assert res.stopped and ticks <= BRAKE_TICKS


# -- the real servo process -----------------------------------------------------------

PARENT = """
import sys, time
import numpy as np
from hrc.robot.arm.xarm import XArm, XArmSettings
from hrc.xarm.sdk_ports import XArmPorts
from hrc.robot.servo.process import ServoProcess, ServoProcessConfig
import functools
c, n, r, rr = map(int, sys.argv[1:5])
ports = XArmPorts(control=c, normal=n, rich=r, real=rr)
sp = ServoProcess(functools.partial(XArm, XArmSettings(host="127.0.0.1", ports=ports)),
                  ServoProcessConfig(parent_timeout_s=2.0))
sp.start()
t = np.arange(250 * 60) / 250.0
traj = np.zeros((len(t), 7))
traj[:, 0] = 0.3 * (1 - np.cos(2 * np.pi * 0.5 * t))  # a minute of motion
sp.send_trajectory(traj)
print("PID", sp.process.pid, flush=True)
while True:
    sp.heartbeat()
    time.sleep(0.05)
"""


def gone(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, IndexError):
        return True
    return state in {"Z", "X"}


@pytest.fixture
def emu():  # type: ignore[no-untyped-def]
    assert not uds_files()
    with EmulatorThread(EmulatorConfig.free_ports()) as e:
        yield e
    assert not uds_files()


def servo_times(emu: EmulatorThread) -> list[int]:
    return [r.t_ns for r in emu.records() if r.code == SERVO]


def wait(cond, timeout_s: float) -> bool:  # type: ignore[no-untyped-def]
    return bool(wait_until(cond, timeout_s))


@pytest.mark.slow
def test_daemon_death_mid_trajectory_stops_the_arm(emu: EmulatorThread) -> None:
    p = emu.ports
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    parent = subprocess.Popen(
        [sys.executable, "-c", PARENT, str(p.control), str(p.normal), str(p.rich), str(p.real)],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        text=True,
    )
    child = 0
    try:
        assert parent.stdout is not None
        line = ""
        while not line.startswith("PID "):  # the SDK prints its own lines first
            line = parent.stdout.readline()
            assert line, "the parent ended before starting its servo process"
        child = int(line.split()[1])
        assert wait(lambda: len(servo_times(emu)) > 100, 60), "the trajectory did not start"
        t_kill = time.monotonic_ns()
        parent.send_signal(signal.SIGKILL)
        parent.wait(10)
        assert wait(lambda: gone(child), 30), "the servo process outlived its parent"
        t_gone = time.monotonic_ns()
        # Its connections close once the emulator has read all it sent: the record is whole.
        wait_until(lambda: emu.open_connections() == 0, what="the dead child's links closed")
        last = servo_times(emu)[-1]
        stop_ms = (last - t_kill) / 1e6
        print(
            f"parent SIGKILL: last servo command {stop_ms:.0f} ms later, "
            f"servo process gone after {(t_gone - t_kill) / 1e6:.0f} ms"
        )
        # It stopped because its parent died, long before the minute of motion ended
        # (parent_timeout_s + braking; how long that takes is the host's, not asserted).
        assert len(servo_times(emu)) < 250 * 30
        assert emu.open_connections() == 0  # nothing more can come: no link is left
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait()
        if child and not gone(child):
            with contextlib.suppress(ProcessLookupError):
                os.kill(child, signal.SIGKILL)


@pytest.mark.slow
def test_arm_error_mid_trajectory_stops_at_once(emu: EmulatorThread) -> None:
    sp = ServoProcess(
        functools.partial(XArm, XArmSettings(host="127.0.0.1", ports=emu.ports)),
        ServoProcessConfig(),
    )
    sp.start()
    try:
        t = np.arange(250 * 6) / 250.0
        traj = np.zeros((len(t), 7))
        traj[:, 0] = 0.3 * (1 - np.cos(2 * np.pi * 0.5 * t))
        sp.send_trajectory(traj)
        assert wait(lambda: (sp.heartbeat(), len(servo_times(emu)) > 100)[1], 20)
        t_err = time.monotonic_ns()
        emu.inject_error(24)
        assert wait(lambda: (sp.heartbeat(), bool(sp.results))[1], 10)
        res = sp.results[0]
        accepted_after = [r.t_ns for r in emu.records() if r.code == SERVO and r.t_ns > t_err]
        stop_ms = ((accepted_after[-1] if accepted_after else t_err) - t_err) / 1e6
        print(
            f"C24: last servo command {stop_ms:.1f} ms after the error, "
            f"{len(accepted_after)} commands after it"
        )
        assert res.arm_error == 24
        assert len(accepted_after) <= 2  # the command in flight, at most one more
        # The servo process refuses to command the arm until it is recovered.
        n = len(servo_times(emu))
        sp.send_trajectory(traj[:50])
        assert wait(lambda: (sp.heartbeat(), len(sp.results) == 2)[1], 10)
        assert sp.results[1].rows_sent == 0 and sp.results[1].arm_error == 24
        assert len(servo_times(emu)) == n
    finally:
        sp.close()


def test_a_non_finite_first_row_holds_those_joints_instead_of_failing() -> None:
    fake = FakeClock()
    stop = threading.Event()
    arm = ScriptedArm(fake, np.zeros(7), stalls={}, stop_at=None, error_at=None, stop=stop)
    traj = np.zeros((20, 7))
    traj[:, 0] = 0.05
    traj[0, 1] = np.nan
    res = ServoLoop(arm, LIM, P, clock=fake).run_trajectory(traj, stop_event=stop)
    check_commands(np.zeros(7), servo_rows(arm))
    assert res.arm_error == 0 and res.rows_sent == 20
