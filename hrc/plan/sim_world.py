"""The sim arm with an object to grasp: what ``hrc-robot plan`` runs the closed loop on.

``GraspWorldArm`` is ``SimArm`` plus one object of ``width`` (gripper units).
A gripper target below ``CLOSE_BELOW`` after an open gripper is a grasp
attempt: the first ``misses`` attempts miss (the gripper reaches its target,
no current); the others hold the object (the reading stops at ``width``, the
gripper current reads ``current_a``) until the gripper opens again. Joint
torques read zero, as on the plain sim arm. ``haptic_extras`` makes
``read_haptic_state`` see the current.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Final

import numpy as np

from hrc.robot.arm.sim import SimArm
from hrc.robot.servo.limits import N_JOINTS

CLOSE_BELOW: Final = 600.0


class GraspWorldArm(SimArm):
    def __init__(self, *args: Any, width: float = 225.0, current_a: float = 0.4,
                 misses: int = 0, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.width = width
        self.current_a = current_a
        self.misses_left = misses
        self.holding = False
        self.attempts = 0
        self._open = float(self._q[N_JOINTS]) >= CLOSE_BELOW

    def set_gripper(self, pos: float) -> None:
        super().set_gripper(pos)
        if pos >= CLOSE_BELOW:
            self._open, self.holding = True, False
            return
        if self._open:  # closing from open: a grasp attempt
            self._open = False
            self.attempts += 1
            if self.misses_left > 0:
                self.misses_left -= 1
            else:
                self.holding = True
        if self.holding:
            self._q[N_JOINTS] = max(float(self._q[N_JOINTS]), self.width)

    def haptic_extras(self) -> tuple[Sequence[float], float]:
        return np.zeros(N_JOINTS).tolist(), self.current_a if self.holding else 0.0
