"""A planned response as the robot daemon runs it: one action's trajectory at a
time, the next planned from the pose the servo process reports."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hrc.errors import ConfigError
from hrc.plan.episode import PlanEpisode, haptic_state_of
from hrc.plan.planner import Planner
from hrc.plan.task import load_task

TASK = Path(__file__).resolve().parents[1] / "hrc" / "tasks" / "handover"


def episode(uniform: bool = False) -> PlanEpisode:
    task = load_task(TASK)
    model, name = task.action_model(uniform=uniform)
    return PlanEpisode(task, Planner(task.grammar, model, model_name=name))


@pytest.mark.parametrize("uniform", [False, True])
def test_a_plan_runs_action_by_action_to_its_end(uniform: bool) -> None:
    ep = episode(uniform)
    step, traj = ep.start(None)
    done: list[str] = []
    last_end = np.zeros(7)
    while traj is not None:
        assert step.action is not None
        done.append(step.action)
        assert traj.shape[1] == 7 and np.all(np.isfinite(traj))
        if len(done) > 1:  # each action starts exactly where the previous ended
            assert np.allclose(traj[0], last_end)
        last_end = traj[-1]
        step, traj = ep.finished(traj[-1])
    # The reported pose is the trajectory's own end: with no object in the way the
    # gripper closes fully, which the haptic model reads as a missed grasp and
    # regrabs (at most max_repeats times); the grammar alone goes straight on.
    grabs = done.index("lift")
    assert done[:grabs] == ["grab"] * grabs and 1 <= grabs <= (1 if uniform else 3)
    assert done[grabs:] == ["lift", "move", "place"]
    assert step.action is None and not ep.active
    with pytest.raises(ConfigError, match="no plan is running"):
        ep.finished(last_end)


def test_haptic_state_from_a_pose() -> None:
    s = haptic_state_of([0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 700.0])
    assert s.shape == (14,) and s[0] == 0.1 and s[12] == 700.0 and not s[6:12].any()
    with pytest.raises(ConfigError):
        haptic_state_of([np.nan] * 7)
