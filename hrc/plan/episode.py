"""A planned response in the robot daemon: one action at a time, closed loop.

The daemon does not own the arm (the servo process does), so the loop closes
over what the servo process reports: each finished trajectory's final pose
(``RunResult.final_q``) is the haptic state the planner sees for the next
step (joint torques and gripper current are not reported yet: zeros, as the
shipped task's demonstrations have them). The first action starts from the
last pose the daemon heard of (or the task's start pose); the servo loop's
smooth approach covers any difference.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from hrc.demos.actions import N_ROBOT_HAPTIC
from hrc.errors import ConfigError
from hrc.plan.planner import Planner, PlanStep
from hrc.plan.runner import action_trajectory
from hrc.plan.task import Task
from hrc.robot.promp import DT

FloatArray = npt.NDArray[np.float64]


def haptic_state_of(q: npt.ArrayLike) -> FloatArray:
    """The planner's (14,) haptic state from a 7-value pose (joints + gripper)."""
    pose = np.asarray(q, dtype=np.float64).reshape(-1)
    if pose.shape != (7,) or not np.all(np.isfinite(pose)):
        raise ConfigError(f"a pose is 7 finite values, got {pose.shape}")
    out = np.zeros(N_ROBOT_HAPTIC)
    out[:6] = pose[:6]
    out[12] = pose[6]
    return out


@dataclass
class PlanEpisode:
    """``start`` -> the first action's trajectory; ``finished(final_q)`` after each
    action -> the next one's, or None when the plan has ended."""

    task: Task
    planner: Planner
    dt: float = DT
    steps: list[PlanStep] = field(default_factory=list)
    active: bool = False

    def start(self, q_now: npt.ArrayLike | None) -> tuple[PlanStep, FloatArray | None]:
        self.planner.reset()
        self.steps.clear()
        self.active = True
        q = self.task.start if q_now is None else np.asarray(q_now, dtype=np.float64)
        return self._step(q)

    def finished(self, final_q: npt.ArrayLike) -> tuple[PlanStep, FloatArray | None]:
        if not self.active:
            raise ConfigError("no plan is running")
        return self._step(np.asarray(final_q, dtype=np.float64))

    def abort(self) -> None:
        self.active = False

    def _step(self, q: FloatArray) -> tuple[PlanStep, FloatArray | None]:
        step = self.planner.next_action(haptic_state_of(q) if self.steps else None)
        self.steps.append(step)
        if step.action is None:
            self.active = False
            return step, None
        traj = action_trajectory(self.task.promps[step.action], q, dt=self.dt)
        return step, traj
