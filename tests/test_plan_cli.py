"""hrc-robot plan and build-task."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hrc.cli.robot import main

SHIPPED = str(Path(__file__).resolve().parents[1] / "hrc" / "tasks" / "handover")


def test_plan_json_explains_every_step(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plan", "--task", SHIPPED, "--json", "--misses", "1"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["model"] == "haptic" and out["complete"] is True
    assert out["sentence"] == ["grab", "grab", "lift", "move", "place"]
    second = out["steps"][1]
    assert second["action"] == "grab" and second["grammar_prob"] == pytest.approx(0.2)
    assert second["alternatives"][0]["action"] == "lift"
    assert out["steps"][-1]["end"] is True
    assert out["rows"] > out["open_loop_rows"] - 10


def test_plan_uniform_text(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plan", "--task", SHIPPED, "--uniform", "--misses", "1"]) == 0
    out = capsys.readouterr().out
    assert "sentence: grab lift move place" in out
    assert "rejected: grab" in out


def test_bad_task_is_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plan", "--task", str(tmp_path)]) == 2
    assert "task.json" in capsys.readouterr().err


@pytest.mark.slow
def test_build_task_small(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "t"
    assert main(["build-task", "handover", "--out", str(out), "--demos", "6", "--epochs", "5",
                 "--quiet", "--keep-demos", str(tmp_path / "demos")]) == 0
    assert "handover: 6 demos" in capsys.readouterr().out
    assert {p.name for p in out.iterdir()} == {
        "task.json", "handover.pcfg", "haptic.onnx", "grab.promp", "lift.promp", "move.promp",
        "place.promp"}
    assert len(list((tmp_path / "demos").iterdir())) == 6
    assert main(["plan", "--task", str(out), "--uniform"]) == 0
