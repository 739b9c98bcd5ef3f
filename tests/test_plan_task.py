"""Tasks on disk, the haptic model at run time, trajectories and the closed loop."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from hrc.errors import ConfigError
from hrc.plan.haptic_model import HapticModel, UniformModel, read_haptic_state
from hrc.plan.haptic_spec import END, HapticSpec
from hrc.plan.planner import Planner
from hrc.plan.runner import action_trajectory, run_closed_loop, sentence_trajectory
from hrc.plan.sim_world import GraspWorldArm
from hrc.plan.task import MANIFEST, load_task
from hrc.robot.arm.sim import SimArm
from hrc.robot.servo.limits import JointLimits

SHIPPED = Path(__file__).resolve().parents[1] / "hrc" / "tasks" / "handover"


@pytest.fixture(scope="module")
def task():  # type: ignore[no-untyped-def]
    return load_task(SHIPPED)


def test_shipped_task_loads(task) -> None:  # type: ignore[no-untyped-def]
    assert task.name == "handover"
    assert task.actions == ("grab", "lift", "move", "place")
    assert set(task.promps) == set(task.actions)
    model, name = task.action_model()
    assert name == "haptic" and isinstance(model, HapticModel)
    assert model.outputs == (*task.actions, END)
    assert task.built["haptic"]["val_accuracy"] >= 0.95


@pytest.mark.parametrize("misses", [0, 1, 2])
def test_closed_loop_grabs_again_after_a_missed_grasp(task, misses: int) -> None:  # type: ignore[no-untyped-def]
    model, name = task.action_model()
    arm = GraspWorldArm(task.start, misses=misses)
    arm.connect()
    run = run_closed_loop(task, Planner(task.grammar, model, model_name=name), arm)
    assert run.sentence == ("grab",) * (misses + 1) + ("lift", "move", "place")
    assert run.complete and not arm.holding and arm.error_code == 0
    assert arm.attempts == misses + 1
    # between actions the arm was read: after a miss no current, after a grasp current
    assert run.states[1][13] == (0.0 if misses else arm.current_a)


def test_uniform_model_ignores_the_missed_grasp(task) -> None:  # type: ignore[no-untyped-def]
    model, name = task.action_model(uniform=True)
    arm = GraspWorldArm(task.start, misses=1)
    arm.connect()
    run = run_closed_loop(task, Planner(task.grammar, model, model_name=name), arm)
    assert run.sentence == ("grab", "lift", "move", "place")


def test_repeat_cap_bounds_endless_misses(task) -> None:  # type: ignore[no-untyped-def]
    model, _ = task.action_model()
    arm = GraspWorldArm(task.start, misses=10)
    arm.connect()
    run = run_closed_loop(task, Planner(task.grammar, model, max_repeats=3), arm)
    assert run.sentence == ("grab", "grab", "grab", "lift", "move", "place")


def test_trajectories_start_where_asked_and_join_without_jumps(task) -> None:  # type: ignore[no-untyped-def]
    q0 = task.start + np.array([0.05, -0.03, 0.02, 0.0, 0.04, -0.02, 0.0])
    t = action_trajectory(task.promps["grab"], q0)
    assert np.array_equal(t[0], q0)
    whole, starts = sentence_trajectory(task, ["grab", "lift", "move", "place"], q0)
    assert starts[0] == 0 and len(starts) == 4
    assert np.array_equal(whole[0], q0)
    step = np.abs(np.diff(whole[:, :6], axis=0)).max() / 0.004
    assert step < JointLimits().max_speed
    assert whole[-1, 6] > 800  # placed: the gripper is open again
    with pytest.raises(ConfigError, match="unknown action"):
        sentence_trajectory(task, ["fly"])
    with pytest.raises(ConfigError):
        action_trajectory(task.promps["grab"], np.zeros(3))


def test_haptic_state_of_a_plain_sim_arm_has_zero_torque_and_current() -> None:
    q = np.array([0.1, 0.2, -0.3, 0.0, 0.5, 0.0, 400.0])
    s = read_haptic_state(SimArm(q))
    assert s.shape == (14,)
    assert np.array_equal(s[:6], q[:6]) and s[12] == 400.0
    assert not s[6:12].any() and s[13] == 0.0


def test_grasp_world_holds_unless_it_misses() -> None:
    arm = GraspWorldArm(np.append(np.zeros(6), 850.0), width=200.0, misses=1)
    arm.set_gripper(100.0)
    assert not arm.holding and arm.joints()[6] == 100.0
    arm.set_gripper(850.0)
    arm.set_gripper(100.0)
    assert arm.holding and arm.joints()[6] == 200.0
    assert read_haptic_state(arm)[13] == arm.current_a


def test_haptic_model_checks_its_input() -> None:
    model = HapticModel.load(SHIPPED / "haptic.onnx")
    p = model.predict(np.zeros(14), "grab")
    assert p.shape == (5,) and abs(p.sum() - 1) < 1e-5
    with pytest.raises(ConfigError, match="14 finite"):
        model.predict(np.zeros(13), "grab")
    with pytest.raises(ConfigError, match="unknown previous"):
        model.predict(np.zeros(14), "fly")
    with pytest.raises(ConfigError, match="14 finite"):
        UniformModel(("a",)).predict([np.nan] * 14, None)


def test_haptic_model_load_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="no such"):
        HapticModel.load(tmp_path / "none.onnx")
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"\x08\x01garbage" * 10)
    with pytest.raises(ConfigError, match="onnxruntime"):
        HapticModel.load(junk)
    intent = Path(__file__).resolve().parents[1] / "hrc" / "models" / "intent.onnx"
    with pytest.raises(ConfigError, match="not an hrc haptic model"):
        HapticModel.load(intent)


def test_spec_metadata_round_trip_and_errors() -> None:
    spec = HapticSpec(("a", "b"))
    assert HapticSpec.from_metadata(spec.to_metadata()).actions == ("a", "b")
    md = spec.to_metadata()
    with pytest.raises(ConfigError, match="format"):
        HapticSpec.from_metadata(md | {"hrc.haptic.format": "x"})
    with pytest.raises(ConfigError, match="JSON"):
        HapticSpec.from_metadata(md | {"hrc.haptic.actions": "[a"})
    with pytest.raises(ConfigError, match="distinct"):
        HapticSpec(("a", "a"))
    with pytest.raises(ConfigError, match="robot inputs"):
        HapticSpec.from_metadata(md | {"hrc.haptic.robot_inputs": '["x"]'})


def _copy(tmp_path: Path) -> Path:
    dest = tmp_path / "t"
    shutil.copytree(SHIPPED, dest)
    return dest


def _edit(folder: Path, **changes: object) -> None:
    mp = folder / MANIFEST
    obj = json.loads(mp.read_text())
    for k, v in changes.items():
        if v is None and k != "haptic_model":
            obj.pop(k)
        else:
            obj[k] = v
    mp.write_text(json.dumps(obj))


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"format": "nope"}, "format"),
        ({"grammar": "missing.pcfg"}, "grammar: no such file"),
        ({"actions": {"grab": "grab.promp"}}, "differ"),
        ({"actions": "grab.promp"}, "actions"),
        ({"start": [0.0] * 6}, "start"),
        ({"name": ""}, "name"),
        ({"extra": 1}, "unknown keys"),
        ({"haptic_model": "nope.onnx"}, "haptic_model"),
    ],
)
def test_bad_manifests_are_config_errors(tmp_path: Path, changes: dict[str, object],
                                         match: str) -> None:
    folder = _copy(tmp_path)
    _edit(folder, **changes)
    with pytest.raises(ConfigError, match=match):
        load_task(folder)


def test_no_model_means_uniform_and_other_file_errors(tmp_path: Path) -> None:
    folder = _copy(tmp_path)
    _edit(folder, haptic_model=None)
    assert load_task(folder).action_model()[1] == "uniform"
    with pytest.raises(ConfigError, match="missing"):
        load_task(tmp_path)
    (folder / MANIFEST).write_text("{")
    with pytest.raises(ConfigError, match="not JSON"):
        load_task(folder)
    folder = _copy(tmp_path / "b")
    (folder / "lift.promp").write_bytes(b"not a zip")
    with pytest.raises(ConfigError, match="npz"):
        load_task(folder)
