"""End to end on 2 cores: train a small model on synthetic demonstrations, export it,
evaluate it on held-out ones under the daemon's decision policy; the issue's goals hold.
Then the same through the CLI on hrc.demos folders."""

from __future__ import annotations

import io
import json
import time

import pytest

torch = pytest.importorskip("torch")

from intent_synth import demos  # noqa: E402

from hrc.learn.evaluate import evaluate, write_report  # noqa: E402
from hrc.learn.sequences import classes_from_labels, encode_labels  # noqa: E402
from hrc.train.export import export_intent  # noqa: E402
from hrc.train.intent import TrainConfig, train_intent  # noqa: E402
from hrc.train.progress import ProgressBar  # noqa: E402


def test_small_model_meets_the_goals_on_held_out_demonstrations(tmp_path):
    t0 = time.perf_counter()
    train = demos(5, seed=1)  # 5 waves, 5 grabs, 5 stands
    held_out = demos(3, seed=2)  # other people, other gestures
    classes = classes_from_labels(s.labels for s in train)
    data = [(s.features, encode_labels(s.labels, classes)) for s in train]
    bar = io.StringIO()
    cfg = TrainConfig.small(epochs=30)
    trained = train_intent(
        data, classes, [s.name for s in train], cfg, progress=ProgressBar(cfg.epochs, bar)
    )
    assert bar.getvalue().count("\n") == len(trained.history.epochs)
    path = tmp_path / "intent.onnx"
    exp = export_intent(trained, path, held_out=[s.features for s in held_out])
    assert exp.max_abs_diff <= 1e-5
    report = evaluate(path, held_out)
    files = write_report(report, tmp_path / "report")
    assert files[0].name == "report.md"
    goals = {g.name: g for g in report.goals}
    assert report.frame_accuracy >= 0.97, goals
    assert all(e.detected for e in report.gestures), report.gestures
    assert len(report.gestures) == 6
    assert report.false_triggers() == []
    assert goals["median detection latency (s)"].value < 0.3
    assert all(g.passed for g in report.goals)
    assert report.history is not None and report.history.best_epoch >= 1
    assert time.perf_counter() - t0 < 60


def test_cli_train_and_eval_on_demo_folders(tmp_path, capsys):
    synth = pytest.importorskip("hrc.demos.synth")
    from hrc.cli.robot import main  # noqa: PLC0415

    synth.synth_demos(tmp_path / "train", ("wave", "grab"), 3, 1, label_truth=True)
    synth.synth_demos(tmp_path / "test", ("wave", "grab"), 1, 2, label_truth=True)
    model = tmp_path / "m.onnx"
    rc = main(
        [
            "train-intent",
            str(tmp_path / "train"),
            "-o",
            str(model),
            "--small",
            "--epochs",
            "8",
            "--val-fraction",
            "0.34",
        ]
    )
    out, err = capsys.readouterr()
    assert rc == 0, err
    summary = json.loads(out)
    assert summary["classes"] == ["stand", "wave", "grab"]
    assert summary["params_keras"] == 10_099 and summary["params_torch"] == 10_291
    assert summary["parity_max_abs_diff"] <= 1e-5
    assert summary["val_demos"] == 2 and summary["train_demos"] == 4
    assert "epoch 1/8" in err
    assert model.exists() and (tmp_path / "m.onnx.history.json").exists()
    rc = main(["eval-intent", str(model), str(tmp_path / "test"), "--out", str(tmp_path / "r")])
    out, err = capsys.readouterr()
    assert rc == 0, err
    ev = json.loads(out)
    assert ev["gestures"] == 2
    assert 0.5 < ev["frame_accuracy"] <= 1.0
    d = json.loads((tmp_path / "r" / "report.json").read_text())
    assert d["history"]["layers"] == [32, 16]
    # Unlabelled folders are refused with a clear message, not a traceback.
    synth.synth_demos(tmp_path / "raw", ("wave",), 1, 3)
    assert (
        main(["eval-intent", str(model), str(tmp_path / "raw"), "--out", str(tmp_path / "x")]) == 2
    )
    assert "no labels" in capsys.readouterr().err
