"""What the robot daemon builds from its configuration at start-up, in one place.

``RobotDaemon`` and the start-up validation (``hrc.ops.validate_robot``, used by
``hrc-robot check-config`` and ``hrc-robot run``) call the same functions here,
so a configuration that check-config passes is one the daemon can build:
``load_response`` (a ProMP file or a planned task), ``intent_decoder`` (the
``[intent] decoder`` over the model's classes) and ``check_response`` (the
trajectory the daemon would send stays inside the arm's limits).
"""

from __future__ import annotations

import numpy as np

from hrc.errors import ConfigError
from hrc.plan.episode import PlanEpisode
from hrc.plan.planner import Planner
from hrc.plan.task import load_task
from hrc.robot.config import RobotConfig
from hrc.robot.intent.decision import DecisionPolicy
from hrc.robot.intent.gep_decoder import GepDecoder, make_decoder
from hrc.robot.intent.model_spec import ModelSpec
from hrc.robot.promp import ProMP, load
from hrc.robot.servo.limits import N_JOINTS, JointLimits, check_limits


def load_response(path: str) -> ProMP | PlanEpisode:
    """A ProMP file, or a task (task.json): planned action by action."""
    if path.endswith("task.json"):
        task = load_task(path)
        model, name = task.action_model()
        return PlanEpisode(task, Planner(task.grammar, model, model_name=name))
    return load(path)


def intent_decoder(config: RobotConfig, spec: ModelSpec) -> DecisionPolicy | GepDecoder:
    """The decision policy or GEP decoder ``[intent]`` asks for, over ``spec``'s classes."""
    ic = config.intent
    return make_decoder(
        ic.decoder,
        threshold=ic.threshold if ic.threshold is not None else spec.threshold,
        min_time_s=ic.min_time_s,
        refractory_s=ic.refractory_s,
        classes=spec.classes,
        max_gap_s=config.network.stale_ms / 1e3,
        grammar=ic.grammar,
        commit_prob=ic.commit_prob,
        reset_rest_s=ic.reset_rest_s,
        max_frames=ic.max_frames,
    )


def check_response(promp: ProMP, dt: float, limits: JointLimits) -> None:
    """``ConfigError`` unless the mean trajectory the daemon sends (at the servo
    period ``dt``) has a sane length and stays inside the joint position and
    speed limits. The gripper is clamped by the servo limiter, as the planner
    does, so a ProMP mean that overshoots it by a little is not refused."""
    if promp.dims != N_JOINTS + 1:
        raise ConfigError(f"has {promp.dims} dims; a response needs {N_JOINTS} joints + gripper")
    traj = promp.mean_trajectory(dt=dt)  # ConfigError for an absurd duration (> an hour)
    q = np.array(traj, dtype=np.float64)
    q[:, N_JOINTS] = np.clip(q[:, N_JOINTS], limits.gripper_min, limits.gripper_max)
    try:
        check_limits(q, dt, limits)
    except ConfigError as exc:
        j = q[:, :N_JOINTS]
        out = (j < limits.lower_array()) | (j > limits.upper_array())
        which = [f"j{i + 1}" for i in np.flatnonzero(out.any(axis=0))]
        where = f" ({', '.join(which)})" if which else ""
        raise ConfigError(f"its mean trajectory is infeasible: {exc.problem}{where}") from None


__all__ = ["check_response", "intent_decoder", "load_response"]
