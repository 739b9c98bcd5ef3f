"""From planned actions to 250 Hz trajectories, and the closed loop on an arm.

Each action's ProMP is conditioned on the pose where the previous action ended
(``ProMP.condition_start``); the conditioned mean reaches that pose only as far
as the demonstrations allow, so the remaining offset is faded out over the
first ``blend`` share of the action with a minimum-jerk ramp: the first row is
exactly the start pose, and nothing jumps between actions. Every trajectory is
checked against the xArm 6 position and speed limits before it is returned
(``ConfigError`` when infeasible: the servo limiter is a safety net, not a planner).

``sentence_trajectory`` is the open-loop answer for the servo process (one
array for the whole sentence); ``run_closed_loop`` executes one action at a
time and reads the arm's haptic state after each to plan the next, as
Algorithm S1 does.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np
import numpy.typing as npt

from hrc.errors import ConfigError
from hrc.plan.haptic_model import read_haptic_state
from hrc.plan.planner import Planner, PlanStep
from hrc.plan.task import Task
from hrc.robot.arm.base import Arm
from hrc.robot.promp import DT, ProMP
from hrc.robot.servo.limits import JointLimits, check_limits

FloatArray = npt.NDArray[np.float64]

DEFAULT_BLEND: Final = 0.3
GRIPPER_STEP: Final = 1.0  # gripper targets are sent on a change of at least this much


def action_trajectory(
    promp: ProMP, q_start: npt.ArrayLike, *, dt: float = DT, blend: float = DEFAULT_BLEND,
    sigma: float = 1e-4, limits: JointLimits | None = None,
) -> FloatArray:
    """(N, 7) mean trajectory of ``promp`` starting exactly at ``q_start``."""
    q0 = np.asarray(q_start, dtype=np.float64)
    if q0.shape != (promp.dims,) or not np.all(np.isfinite(q0)):
        raise ConfigError(f"start pose must be {promp.dims} finite values, got {q0.shape}")
    if not 0.0 < blend <= 1.0:
        raise ConfigError(f"blend must be in (0, 1], got {blend}")
    traj: FloatArray = promp.condition_start(q0, sigma=sigma).mean_trajectory(dt=dt)
    u = np.linspace(0.0, 1.0, len(traj)) / blend
    u = np.clip(u, 0.0, 1.0)
    fade = 1.0 - u * u * u * (10 - 15 * u + 6 * u * u)
    traj += (q0 - traj[0])[None, :] * fade[:, None]
    lim = limits or JointLimits()
    traj[:, 6] = np.clip(traj[:, 6], lim.gripper_min, lim.gripper_max)
    check_limits(traj, dt, lim)
    return traj


def sentence_trajectory(
    task: Task, sentence: Sequence[str], q_start: npt.ArrayLike | None = None, *,
    dt: float = DT, blend: float = DEFAULT_BLEND,
) -> tuple[FloatArray, tuple[int, ...]]:
    """The whole 250 Hz trajectory (M, 7) of ``sentence`` from ``q_start`` (default the
    task's start), and the row where each action begins."""
    q = task.start if q_start is None else np.asarray(q_start, dtype=np.float64)
    parts: list[FloatArray] = []
    starts: list[int] = []
    rows = 0
    for a in sentence:
        if a not in task.promps:
            raise ConfigError(f"unknown action {a!r} (task actions: {', '.join(task.actions)})")
        traj = action_trajectory(task.promps[a], q, dt=dt, blend=blend)
        if parts:  # its first row is the previous action's last
            traj = traj[1:]
        starts.append(rows)
        parts.append(traj)
        rows += len(traj)
        q = parts[-1][-1]
    if not parts:
        return np.asarray(q, dtype=np.float64).reshape(1, -1), ()
    return np.concatenate(parts), tuple(starts)


def execute(arm: Arm, traj: FloatArray, *, tick: Callable[[], None] | None = None) -> None:
    """Send ``traj`` to ``arm`` row by row (gripper on change); ``tick`` between rows
    paces it (none: as fast as the arm takes it, for the sim arm)."""
    last_grip = float(arm.joints()[6])
    for row in traj:
        arm.servo_j(row[:6])
        if abs(float(row[6]) - last_grip) >= GRIPPER_STEP:
            arm.set_gripper(float(row[6]))
            last_grip = float(row[6])
        if arm.error_code:
            raise ConfigError(f"the arm faulted (code {arm.error_code}): "
                              f"{arm.errors[-1].message if arm.errors else ''}")
        if tick is not None:
            tick()


@dataclass(frozen=True, eq=False)
class PlanRun:
    """What ``run_closed_loop`` did: every step (the last one the end) and the
    trajectory of each executed action, in order."""

    steps: tuple[PlanStep, ...]
    trajectories: tuple[FloatArray, ...]
    states: tuple[FloatArray, ...]  # haptic state read before each step

    @property
    def sentence(self) -> tuple[str, ...]:
        return tuple(s.action for s in self.steps if s.action is not None)

    @property
    def complete(self) -> bool:
        return bool(self.steps) and self.steps[-1].complete

    @property
    def rows(self) -> int:
        return sum(len(t) for t in self.trajectories)


def run_closed_loop(
    task: Task, planner: Planner, arm: Arm, *, dt: float = DT, blend: float = DEFAULT_BLEND,
    tick: Callable[[], None] | None = None,
) -> PlanRun:
    """Plan, execute, read the haptic state, plan the next, until the planner ends."""
    planner.reset()
    trajs: list[FloatArray] = []
    states: list[FloatArray] = []
    while True:
        state = read_haptic_state(arm)
        states.append(state)
        step = planner.next_action(state)
        if step.action is None:
            break
        traj = action_trajectory(task.promps[step.action], arm.joints(), dt=dt, blend=blend)
        execute(arm, traj, tick=tick)
        trajs.append(traj)
    return PlanRun(planner.steps, tuple(trajs), tuple(states))
