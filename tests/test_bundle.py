"""The bundled models: they load, they are what manifest.json says, and the
documented build still builds and meets the evaluation goals (a small run)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hrc.models import INTENT, RESPONSES, bundled
from hrc.robot.config import load_robot_config
from hrc.robot.intent.onnx_model import IntentModel
from hrc.robot.promp import load

REPO = Path(__file__).resolve().parents[1]


def test_shipped_models_load_and_match_the_manifest() -> None:
    manifest = json.loads(bundled("manifest.json").read_text())
    model = IntentModel.load(bundled(INTENT))
    assert list(model.spec.classes) == manifest["intent"]["classes"] == ["stand", "wave", "grab"]
    assert manifest["intent"]["params_keras"] == 183_155  # the thesis architecture
    assert manifest["evaluation"]["goals_passed"] is True
    for g, f in RESPONSES.items():
        p = load(bundled(f))
        assert p.dims == 7
        assert p.duration_s == pytest.approx(manifest["responses"][g]["duration_s"])


def test_shipped_configurations_load_with_bundled_models() -> None:
    for name in ("robot.toml", "robot-sim.toml"):
        cfg = load_robot_config(REPO / "daemons" / name)
        assert Path(cfg.intent.model) == bundled(INTENT)
        assert cfg.arm.kind == "xarm"


def test_a_missing_bundled_model_names_the_key(tmp_path: Path) -> None:
    from hrc.errors import ConfigError  # noqa: PLC0415

    bad = tmp_path / "robot.toml"
    bad.write_text('[intent]\nmodel = "bundled:nope.onnx"\n')
    with pytest.raises(ConfigError, match=r"intent\.model: bundled model nope\.onnx is missing"):
        load_robot_config(bad)


@pytest.mark.slow
def test_the_documented_build_still_meets_its_goals_on_a_small_run(tmp_path: Path) -> None:
    pytest.importorskip("torch")
    from hrc.train.bundle import BundleRecipe, build_bundle  # noqa: PLC0415

    report = build_bundle(
        tmp_path / "models",
        BundleRecipe(per_gesture=8, heldout_per_gesture=3, small=True),
        progress=None,
    )
    assert report.goals_passed, report.manifest["evaluation"]
    names = {p.name for p in report.files}
    assert {"intent.onnx", "wave.promp", "grab.promp", "manifest.json"} <= names
    assert report.manifest["intent"]["parity_max_abs_diff"] <= 1e-5
