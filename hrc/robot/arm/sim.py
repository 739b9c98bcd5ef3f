"""A kinematic xArm 6: executes the latest command, faults like the controller.

A joint command outside the joint ranges raises C23; one whose step from the
previous command implies a joint speed over the limit (at the nominal servo
period) raises C24. In the error state commands are recorded but not executed
until ``clean_error``.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from hrc.robot.arm.base import Arm, ArmFault
from hrc.robot.servo.limits import N_JOINTS, JointLimits

C23_JOINT_LIMIT = 23
C24_SPEED_LIMIT = 24


@dataclass(frozen=True)
class Command:
    """One command as the arm received it."""

    t_ns: int
    kind: str  # "servo" or "gripper"
    values: tuple[float, ...]
    accepted: bool


class SimArm(Arm):
    """Kinematic arm with optional command latency and a record of its commands."""

    def __init__(
        self,
        q0: Sequence[float] | npt.NDArray[np.float64] | None = None,
        limits: JointLimits | None = None,
        *,
        latency_ns: int = 0,
        period_ns: int = 4_000_000,
        speed_margin: float = 1.05,
        clock: Callable[[], int] = time.monotonic_ns,
        max_records: int | None = None,
    ) -> None:
        self.limits = limits or JointLimits()
        start = np.zeros(N_JOINTS + 1) if q0 is None else np.asarray(q0, dtype=np.float64)
        if start.shape == (N_JOINTS,):
            start = np.append(start, 0.0)
        self._q = start.astype(np.float64).copy()
        self.latency_ns = latency_ns
        self.period_ns = period_ns
        self.speed_margin = speed_margin
        self._clock = clock
        self._code = 0
        self._errors: list[ArmFault] = []
        # Every command, or the newest ``max_records`` (a daemon runs for days).
        self.commands: deque[Command] = deque(maxlen=max_records)
        self.connected = False
        self.stopped = False

    def connect(self) -> None:
        self.connected = True

    def _fault(self, t_ns: int, code: int, message: str) -> None:
        self._code = code
        self._errors.append(ArmFault(t_ns, code, message))

    def _wait(self) -> None:
        if self.latency_ns > 0:
            end = self._clock() + self.latency_ns
            time.sleep(self.latency_ns / 1e9)
            while self._clock() < end:
                pass

    def servo_j(self, q: Sequence[float] | npt.NDArray[np.float64]) -> int:
        start = self._clock()
        target = np.asarray(q, dtype=np.float64)
        values = tuple(float(x) for x in target)
        accepted = False
        if self._code == 0 and not self.stopped:
            lo, hi = self.limits.lower_array(), self.limits.upper_array()
            if target.shape != (N_JOINTS,) or not np.all(np.isfinite(target)):
                self._fault(start, C23_JOINT_LIMIT, f"bad joint command {values}")
            elif np.any(target < lo) or np.any(target > hi):
                self._fault(start, C23_JOINT_LIMIT, f"joint command beyond limits {values}")
            else:
                speed = np.max(np.abs(target - self._q[:N_JOINTS])) / (self.period_ns / 1e9)
                if speed > self.limits.max_speed * self.speed_margin:
                    self._fault(start, C24_SPEED_LIMIT, f"joint speed {speed:.3f} rad/s")
                else:
                    self._q[:N_JOINTS] = target
                    accepted = True
        self.commands.append(Command(start, "servo", values, accepted))
        self._wait()
        return self._clock() - start

    def set_gripper(self, pos: float) -> None:
        t = self._clock()
        ok = self._code == 0 and self.limits.gripper_min <= pos <= self.limits.gripper_max
        if ok:
            self._q[N_JOINTS] = pos
        self.commands.append(Command(t, "gripper", (float(pos),), ok))
        self._wait()

    def joints(self) -> npt.NDArray[np.float64]:
        return self._q.copy()

    def stop(self) -> None:
        self.stopped = True

    def close(self) -> None:
        self.connected = False

    def clean_error(self) -> None:
        self._code = 0
        self.stopped = False

    def recover(self) -> None:
        self.clean_error()

    @property
    def error_code(self) -> int:
        return self._code

    @property
    def errors(self) -> list[ArmFault]:
        return list(self._errors)

    def servo_times_ns(self) -> npt.NDArray[np.int64]:
        return np.array([c.t_ns for c in self.commands if c.kind == "servo"], dtype=np.int64)

    def servo_targets(self) -> npt.NDArray[np.float64]:
        rows = [c.values for c in self.commands if c.kind == "servo"]
        return np.array(rows, dtype=np.float64).reshape(-1, N_JOINTS)

    def save_npz(self, path: str | Path) -> None:
        """Every command: servo_t_ns, servo_q (N, 6), servo_ok, gripper_t_ns, gripper_pos."""
        grip = [c for c in self.commands if c.kind == "gripper"]
        np.savez(
            path,
            servo_t_ns=self.servo_times_ns(),
            servo_q=self.servo_targets(),
            servo_ok=np.array([c.accepted for c in self.commands if c.kind == "servo"]),
            gripper_t_ns=np.array([c.t_ns for c in grip], dtype=np.int64),
            gripper_pos=np.array([c.values[0] for c in grip], dtype=np.float64),
        )
