"""End to end on one core: train a small model to convergence on synthetic demonstrations,
export it, evaluate it on held-out ones under the daemon's decision policy; the issue's goals
hold with margins. Then the same through the CLI on hrc.demos folders."""

from __future__ import annotations

import io
import json

import pytest

torch = pytest.importorskip("torch")

from intent_synth import demos  # noqa: E402

from hrc.learn.evaluate import evaluate, write_report  # noqa: E402
from hrc.learn.metrics import GOAL_FRAME_ACCURACY, GOAL_MEDIAN_LATENCY_S  # noqa: E402
from hrc.learn.sequences import classes_from_labels, encode_labels  # noqa: E402
from hrc.robot.intent.decision import DecisionConfig  # noqa: E402
from hrc.train.export import export_intent  # noqa: E402
from hrc.train.intent import TrainConfig, train_intent  # noqa: E402
from hrc.train.progress import ProgressBar  # noqa: E402


@pytest.mark.slow
def test_small_model_meets_the_goals_on_held_out_demonstrations(tmp_path):
    # A fixed synthetic set, trained to convergence (the training loss's plateaus
    # halve the learning rate; 40 epochs at most); held out: other people, other
    # gestures (other seeds). Measured over init seeds, thread counts and CPU code
    # paths (docs/training.md, Reproducibility): frame accuracy 0.980-0.983, median
    # latency 216-225 ms, the wrong gesture never held above 0.57, a gesture during
    # stand never above 0.05.
    train = demos(10, seed=1)  # 10 waves, 10 grabs, 10 stands
    held_out = demos(5, seed=2)
    classes = classes_from_labels(s.labels for s in train)
    data = [(s.features, encode_labels(s.labels, classes)) for s in train]
    bar = io.StringIO()
    cfg = TrainConfig.small(epochs=40, val_fraction=0.0)
    trained = train_intent(
        data, classes, [s.name for s in train], cfg, progress=ProgressBar(cfg.epochs, bar)
    )
    h = trained.history
    assert bar.getvalue().count("\n") == len(h.epochs)
    # Trained into a plateau: the rate was halved (measured: 3 to 6 times).
    assert min(e.lr for e in h.epochs if e.lr is not None) < cfg.lr, h.epochs
    path = tmp_path / "intent.onnx"
    exp = export_intent(trained, path, held_out=[s.features for s in held_out])
    assert exp.max_abs_diff <= 1e-5
    report = evaluate(path, held_out)  # the model's threshold, 0.9
    files = write_report(report, tmp_path / "report")
    assert files[0].name == "report.md"
    goals = {g.name: g for g in report.goals}
    assert all(g.passed for g in report.goals), goals
    assert report.frame_accuracy >= GOAL_FRAME_ACCURACY, goals
    assert len(report.gestures) == 10
    assert all(e.detected for e in report.gestures), report.gestures
    assert report.false_triggers() == []
    assert goals["median detection latency (s)"].value < GOAL_MEDIAN_LATENCY_S
    assert report.history is not None and report.history.best_epoch >= 1
    # Margins in probability, under the daemon's own policy: the right gesture is
    # held above 0.97, the wrong one (and any gesture during stand) never above 0.75.
    strict = evaluate(path, held_out, DecisionConfig(threshold=0.97, classes=classes))
    assert all(e.detected for e in strict.gestures), strict.gestures
    loose = evaluate(path, held_out, DecisionConfig(threshold=0.75, classes=classes))
    assert [t for t in loose.triggers if t.kind in ("wrong", "false")] == [], loose.triggers
    assert all(e.detected for e in loose.gestures), loose.gestures


@pytest.mark.slow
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
            "--threads",
            "2",
        ]
    )
    out, err = capsys.readouterr()
    assert rc == 0, err
    assert "not bit-identical" in err  # a thread count other than 1 says what it costs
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
