"""hrc-robot synth-demos, label, train-promp, promp-sample, plot-promp."""

from __future__ import annotations

import io
import sys
from pathlib import Path

import numpy as np
import pytest

from hrc.cli.robot import main
from hrc.demos.format import read_demo, read_labels
from hrc.demos.onset import motion_span
from hrc.robot.promp import load


@pytest.fixture(scope="module")
def demos(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("demos")
    argv = [
        "synth-demos",
        "--out",
        str(out),
        "--per-gesture",
        "2",
        "--seed",
        "9",
        "--stand-s",
        "1,1.5",
    ]
    assert main(argv) == 0
    return out


def test_synth_demos_writes_folders(demos: Path, capsys: pytest.CaptureFixture[str]) -> None:
    names = sorted(p.name for p in demos.iterdir())
    assert names == ["grab_000", "grab_001", "wave_000", "wave_001"]
    assert read_demo(demos / "wave_001").labels is None


def test_label_span(demos: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    d = demos / "grab_000"
    assert main(["label", str(d), "--start", "5", "--end", "9"]) == 0
    labels = read_labels(d)
    assert labels[4:11] == ("stand", *["grab"] * 5, "stand")
    assert labels.count("grab") == 5
    assert main(["label", str(d), "--start", "9", "--end", "5"]) == 2
    assert "start <= end" in capsys.readouterr().err
    assert main(["label", str(d), "--start", "1"]) == 2
    assert main(["label", str(d), "--suggest", "--start", "1", "--end", "2"]) == 2


def test_label_suggest_prints_and_applies(demos: Path, capsys: pytest.CaptureFixture[str]) -> None:
    d = demos / "wave_000"
    (d / "labels.csv").unlink(missing_ok=True)
    assert main(["label", str(d), "--suggest"]) == 0
    out = capsys.readouterr().out
    assert "wave rows" in out
    assert not (d / "labels.csv").exists()
    assert main(["label", str(d), "--suggest", "--apply"]) == 0
    labels = read_labels(d)
    start, end = (int(v) for v in out.split("rows ")[1].split(" ")[0].split(".."))
    assert labels.index("wave") == start
    assert len(labels) - 1 - labels[::-1].index("wave") == end


def test_label_interactive_with_agg_and_stdin(
    demos: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("matplotlib")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    d = demos / "grab_001"
    png = tmp_path / "demo.png"
    monkeypatch.setattr(sys, "stdin", io.StringIO("\n12\n40\n"))
    assert main(["label", str(d), "--interactive", "--plot", str(png)]) == 0
    labels = read_labels(d)
    assert labels.index("grab") == 12
    assert labels.count("grab") == 29
    assert png.stat().st_size > 10_000
    assert "gesture [grab]" in capsys.readouterr().out
    # Running out of input is a clear error, not a hang or a traceback.
    monkeypatch.setattr(sys, "stdin", io.StringIO("grab\n"))
    assert main(["label", str(d), "--interactive"]) == 2
    assert "end of input" in capsys.readouterr().err


def test_interactive_without_display_or_matplotlib(
    demos: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.delenv("MPLBACKEND", raising=False)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    assert main(["label", str(demos / "grab_001"), "--interactive"]) == 2
    assert "no display" in capsys.readouterr().err
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import fails as if not installed
    assert main(["label", str(demos / "grab_001"), "--interactive"]) == 2
    assert "matplotlib is not installed" in capsys.readouterr().err
    assert main(["plot-promp", "x.promp", "-o", "x.png"]) == 2
    assert "matplotlib is not installed" in capsys.readouterr().err


def test_train_sample_plot(demos: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    model_path = tmp_path / "wave.promp"
    assert main(["train-promp", str(demos), "--gesture", "wave", "-o", str(model_path)]) == 0
    model = load(model_path)
    spans = []
    for name in ("wave_000", "wave_001"):
        d = read_demo(demos / name)
        s = motion_span(d.robot_t_s, d.robot_q)
        assert s is not None
        spans.append(s.end - s.start)
    assert model.duration_s == pytest.approx(np.mean(spans) * 0.004)
    # Mixed gestures need a choice.
    assert main(["train-promp", str(demos), "-o", str(tmp_path / "x.promp")]) == 2
    assert "several gestures" in capsys.readouterr().err
    # Mean trajectory at 250 Hz with per-tick std.
    traj = tmp_path / "traj.csv"
    assert main(["promp-sample", str(model_path), "--duration", "2", "-o", str(traj)]) == 0
    rows = np.loadtxt(traj, delimiter=",", skiprows=1)
    assert rows.shape == (501, 16)
    assert np.allclose(np.diff(rows[:, 1]), 0.004)
    assert np.allclose(rows[:, 2:9], model.mean_trajectory(2.0))
    assert np.all(rows[:, 9:] >= 0)
    # Samples, seeded; conditioned on a final pose.
    goal = model.mean_trajectory()[-1, :6] + 0.02
    argv = [
        "promp-sample",
        str(model_path),
        "--sample",
        "3",
        "--seed",
        "1",
        "-o",
        str(traj),
        "--final-joints",
        ",".join(map(str, goal)),
        "--sigma",
        "1e-8",
    ]
    assert main(argv) == 0
    rows = np.loadtxt(traj, delimiter=",", skiprows=1)
    assert sorted(set(rows[:, 0].astype(int))) == [1, 2, 3]
    first = rows[rows[:, 0] == 1]
    assert not np.allclose(first[:, 2:9], rows[rows[:, 0] == 2][:, 2:9])
    assert main(argv) == 0
    assert np.array_equal(np.loadtxt(traj, delimiter=",", skiprows=1), rows)
    assert main(["promp-sample", str(model_path), "--final-joints", "1,2", "-o", str(traj)]) == 2
    pytest.importorskip("matplotlib")
    png = tmp_path / "fig.png"
    argv = ["plot-promp", str(model_path), "-o", str(png), "--demos", str(demos / "wave_000")]
    assert main(argv) == 0
    assert png.read_bytes()[:4] == b"\x89PNG"
