"""Training and exporting the embodied haptic model; building a task (a small variant)."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest
import torch

from hrc.demos.synth_task import TaskSynthOptions, synth_task_demos
from hrc.errors import ConfigError
from hrc.plan.build import build_task
from hrc.plan.haptic_model import HapticModel
from hrc.plan.planner import Planner
from hrc.plan.runner import run_closed_loop
from hrc.plan.sim_world import GraspWorldArm
from hrc.plan.task import load_task
from hrc.train.haptic import (
    ExportError,
    HapticConfig,
    HapticNet,
    export_haptic,
    load_haptic_data,
    train_haptic,
)

ACTIONS = ("grab", "lift", "move", "place")


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    d = tmp_path_factory.mktemp("demos")
    synth_task_demos(d, 16, 3, TaskSynthOptions(miss_rate=0.4))
    return load_haptic_data([d], ACTIONS)


def test_samples_follow_the_demonstrated_sentences(data) -> None:  # type: ignore[no-untyped-def]
    assert data.human.shape[1] == 20 and data.robot.shape[1] == 14
    end = len(ACTIONS)
    # every demo ends with place -> <end>; a grab is followed by grab or lift
    assert set(data.target[data.prev == ACTIONS.index("place")].tolist()) == {end}
    assert set(data.target[data.prev == 0].tolist()) == {0, 1}
    assert len(np.unique(data.group)) == 16


def test_seed_defaults_are_the_tables() -> None:
    cfg = HapticConfig()
    assert (cfg.ae_hidden, cfg.embedding, cfg.map_hidden, cfg.predictor_hidden) == (
        (64, 16), 8, 128, 64)
    assert (cfg.ae_lr, cfg.lr, cfg.beta, cfg.batch_size, cfg.epochs) == (5e-5, 5e-5, 1.0, 16, 150)
    net = HapticNet(4, cfg, {k: np.zeros(n, np.float32) + (k.endswith("std"))
                             for k, n in (("human_mean", 20), ("human_std", 20),
                                          ("robot_mean", 14), ("robot_std", 14))})
    linears = [m for m in net.ae.modules() if isinstance(m, torch.nn.Linear)]
    assert [m.out_features for m in linears] == [64, 16, 8, 16, 64, 20]
    assert net.predictor.out.out_features == 5
    with pytest.raises(ConfigError):
        HapticConfig(lr=0.0)


def test_train_export_parity_and_determinism(data, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    cfg = HapticConfig(epochs=25, lr=2e-3, ae_lr=2e-3)
    log = io.StringIO()
    a = train_haptic(data, cfg, progress=log)
    b = train_haptic(data, cfg)
    assert "autoencoder epoch 25/25" in log.getvalue()
    for pa, pb in zip(a.net.parameters(), b.net.parameters(), strict=True):
        assert torch.equal(pa, pb)
    assert a.report.train_accuracy > 0.8
    exp = export_haptic(a, tmp_path / "h.onnx")
    assert exp.n_checked > 0 and exp.max_abs_diff <= 1e-5
    model = HapticModel.load(exp.path)
    assert model.actions == ACTIONS and model.spec.embedding == 8
    with pytest.raises(ExportError, match="not kept"):
        export_haptic(a, tmp_path / "bad.onnx", tolerance=-1.0)
    assert not (tmp_path / "bad.onnx").exists()


def test_unknown_actions_in_demos_are_config_errors(tmp_path: Path) -> None:
    synth_task_demos(tmp_path, 1, 1)
    with pytest.raises(ConfigError, match="not one of"):
        load_haptic_data([tmp_path], ("grab", "lift"))


@pytest.mark.slow
def test_build_a_small_task_and_plan_with_it(tmp_path: Path) -> None:
    built = build_task("handover", tmp_path / "task", demos=12, seed=4, epochs=30)
    assert built["promp_occurrences"]["lift"] == 12
    task = load_task(tmp_path / "task")
    model, name = task.action_model()
    arm = GraspWorldArm(task.start, misses=1)
    arm.connect()
    run = run_closed_loop(task, Planner(task.grammar, model, model_name=name), arm)
    assert run.complete and run.sentence[-3:] == ("lift", "move", "place")
    with pytest.raises(ConfigError, match="unknown task"):
        build_task("juggle", tmp_path / "x")
