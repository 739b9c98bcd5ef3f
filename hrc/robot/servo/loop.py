"""The servo loop: one limited command per deadline on an absolute time grid.

Deadlines are ``t0 + k * period``. After a stall (woken past a later deadline)
the missed commands are not sent: the loop resumes at the next deadline on the
same grid and advances the trajectory by one row, so the motion pauses rather
than jumps or bursts (FIELD-NOTES section 6).
"""

from __future__ import annotations

import gc
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt

from hrc.errors import ConfigError, HrcError
from hrc.robot.arm.base import Arm
from hrc.robot.servo.clock import Clock, MonotonicClock
from hrc.robot.servo.limits import N_JOINTS, JointLimits, SafetyLimiter, smooth_move
from hrc.robot.servo.stats import ServoStats

FloatArray = npt.NDArray[np.float64]
MAX_SETTLE_TICKS = 10_000  # braking from full speed takes ~40 ticks; this is a backstop


class StopEvent(Protocol):
    """threading.Event or multiprocessing.Event."""

    def is_set(self) -> bool: ...


@dataclass(frozen=True)
class GripperPolicy:
    """Gripper commands cost several round trips: send only changes, rarely."""

    threshold: float = 5.0  # gripper units (0..850)
    min_interval_ns: int = 100_000_000


@dataclass(frozen=True)
class RunResult:
    """How a trajectory run ended."""

    rows_sent: int  # trajectory rows commanded (approach excluded)
    approach_ticks: int
    stalls: int
    skipped_ticks: int
    stopped: bool  # stop_event was set
    arm_error: int  # the arm's error code when it ended, 0 when none
    duration_ns: int
    t0_ns: int  # the grid: deadline k is t0_ns + k * period_ns
    arm_message: str = ""  # the arm's last fault when arm_error != 0
    #: The arm's pose when the run ended (6 joints + gripper); () when unreadable.
    final_q: tuple[float, ...] = ()


@contextmanager
def gc_paused() -> Iterator[None]:
    """No collector pauses inside the loop; state restored afterwards."""
    was_enabled = gc.isenabled()
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        yield
    finally:
        gc.unfreeze()
        if was_enabled:
            gc.enable()


class ServoLoop:
    """Replays an (N, 7) trajectory (6 joints rad + gripper) on ``arm``."""

    def __init__(
        self,
        arm: Arm,
        limits: JointLimits,
        period_ns: int = 4_000_000,
        stats: ServoStats | None = None,
        *,
        gripper: GripperPolicy | None = None,
        clock: Clock | None = None,
    ) -> None:
        if period_ns <= 0:
            raise ConfigError("period_ns must be positive")
        self.arm = arm
        self.limits = limits
        self.period_ns = period_ns
        self.stats = stats or ServoStats()
        self.gripper = gripper or GripperPolicy()
        self.clock: Clock = clock or MonotonicClock()
        self.limiter: SafetyLimiter | None = None

    def run_trajectory(self, traj: FloatArray, *, stop_event: StopEvent) -> RunResult:
        """Move smoothly to ``traj[0]``, replay every row, brake to rest and hold.

        An arm already in error gets no command: the result carries its code.
        """
        traj = np.asarray(traj, dtype=np.float64)
        if traj.ndim != 2 or traj.shape[1] != N_JOINTS + 1 or traj.shape[0] == 0:
            raise ConfigError(f"trajectory must be (N, {N_JOINTS + 1}), got {traj.shape}")
        if self.arm.error_code != 0:
            # Never command an arm in error: only an explicit recover clears it.
            t = self.clock.now_ns()
            return RunResult(
                0, 0, 0, 0, False, self.arm.error_code, 0, t, self._arm_message(), self._final_q()
            )
        dt = self.period_ns / 1e9
        now_q = np.asarray(self.arm.joints(), dtype=np.float64)
        limiter = SafetyLimiter(self.limits, dt, now_q[:N_JOINTS], float(now_q[N_JOINTS]))
        self.limiter = limiter
        # A non-finite joint in the first row holds that joint where it is (as the
        # limiter holds on a non-finite target) instead of failing the run.
        first = np.where(np.isfinite(traj[0, :N_JOINTS]), traj[0, :N_JOINTS], limiter.q)
        approach = smooth_move(limiter.q, first, self.limits, dt)
        with gc_paused():
            return self._run(traj, approach, limiter, stop_event, float(now_q[N_JOINTS]))

    def _run(
        self,
        traj: FloatArray,
        approach: FloatArray,
        limiter: SafetyLimiter,
        stop_event: StopEvent,
        gripper_now: float,
    ) -> RunResult:
        clock, stats, period = self.clock, self.stats, self.period_ns
        n_approach, n_traj = len(approach), len(traj)
        total = n_approach + n_traj
        start_stalls, start_skipped = stats.stalls, stats.skipped_ticks
        last_grip, last_grip_t = gripper_now, -(1 << 62)
        t0 = clock.now_ns() + period
        k = 0
        i = 0  # next row of approach + trajectory
        settle = 0
        prev_k: int | None = None
        prev_t = 0
        stopped = False
        while True:
            # The command is computed before the sleep so that only the send
            # follows the wake-up (a later stop is seen one tick later).
            if stop_event.is_set():
                stopped = True
            if i < total and not stopped:
                row = approach[i] if i < n_approach else traj[i - n_approach, :N_JOINTS]
                cmd = limiter.apply(row)
                i += 1
            elif (limiter.at_rest and self._gripper_done(traj, last_grip, stopped)) or (
                settle >= MAX_SETTLE_TICKS
            ):
                break
            else:
                # Brake to rest on the last pose (end of trajectory, or stop).
                target = None if stopped else traj[-1, :N_JOINTS]
                cmd = limiter.apply(target)
                settle += 1
            k, now = self._wait_tick(t0, k)
            rtt = self.arm.servo_j(cmd)
            err = None if prev_k is None else (now - prev_t) - (k - prev_k) * period
            stats.command(err, rtt)
            prev_k, prev_t = k, now
            if i > n_approach and not stopped:
                last_grip, last_grip_t = self._gripper(
                    traj[min(i - n_approach, n_traj) - 1, N_JOINTS], last_grip, last_grip_t, now
                )
            if self.arm.error_code != 0:
                break
            k += 1
        return RunResult(
            rows_sent=max(0, min(i - n_approach, n_traj)),
            approach_ticks=min(i, n_approach),
            stalls=stats.stalls - start_stalls,
            skipped_ticks=stats.skipped_ticks - start_skipped,
            stopped=stopped,
            arm_error=self.arm.error_code,
            duration_ns=clock.now_ns() - t0,
            t0_ns=t0,
            arm_message=self._arm_message(),
            final_q=self._final_q(),
        )

    def _final_q(self) -> tuple[float, ...]:
        if self.arm.error_code != 0:
            return ()
        try:
            return tuple(float(x) for x in self.arm.joints())
        except (HrcError, OSError):  # a link that just failed: the error says so
            return ()

    def _arm_message(self) -> str:
        if self.arm.error_code == 0:
            return ""
        errors = self.arm.errors
        return errors[-1].message if errors else f"arm error {self.arm.error_code}"

    def _wait_tick(self, t0: int, k: int) -> tuple[int, int]:
        """Sleep to deadline k; after a stall, to the first deadline still ahead.

        Returns the deadline index actually served and the wake-up time.
        """
        period = self.period_ns
        while True:
            deadline = t0 + k * period
            self.clock.sleep_until(deadline)
            now = self.clock.now_ns()
            late = now - deadline
            self.stats.wake(late)
            if late < period:
                return k, now
            # Past later deadlines: send nothing for them, rejoin the grid.
            skipped = late // period + 1  # deadline k and every one passed since
            self.stats.stall(skipped)
            k += skipped

    def _gripper_done(self, traj: FloatArray, last: float, stopped: bool) -> bool:
        # The rate limit can hold back the final gripper target: wait for it.
        assert self.limiter is not None
        if stopped:
            return True
        return abs(self.limiter.gripper(traj[-1, N_JOINTS]) - last) <= self.gripper.threshold

    def _gripper(self, target: float, last: float, last_t: int, now: int) -> tuple[float, int]:
        assert self.limiter is not None
        g = self.limiter.gripper(target)
        if abs(g - last) > self.gripper.threshold and now - last_t >= self.gripper.min_interval_ns:
            self.arm.set_gripper(g)
            self.stats.gripper_commands += 1
            return g, now
        return last, last_t


def thesis_loop(arm: Arm, traj: FloatArray) -> None:
    """The thesis' replay, kept for the benchmark only: ``sleep(0.004 - elapsed)``.

    Every oversleep and every stall adds to the run time (FIELD-NOTES section 2).
    """
    for row in np.asarray(traj, dtype=np.float64):
        start = time.perf_counter()
        arm.servo_j(row[:N_JOINTS])
        elapsed = time.perf_counter() - start
        # The thesis passed a negative value straight to sleep; clamp it.
        time.sleep(max(0.0, 0.004 - elapsed))
