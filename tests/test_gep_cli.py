"""hrc-robot gep-parse and bench gep (smoke size only)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hrc.bench import gep as bench_gep
from hrc.cli.robot import main

DATA = Path(__file__).parent / "data" / "gep-oracle"
ICML = DATA / "icml_original_parsing_example.json"


def _grammar(tmp_path: Path) -> Path:
    p = tmp_path / "icml.pcfg"
    p.write_text("R -> R '+' R [0.4] | '0' [0.3] | '1' [0.3]\n", encoding="utf-8")
    return p


def test_offline_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["gep-parse", "--grammar", str(_grammar(tmp_path)), "--probs", str(ICML),
               "--classes", "0,1,+"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert out["sentence"] == ["0", "+", "1"]
    assert abs(out["log_prob"] - -0.8557602321341224) < 1e-9
    assert out["labels"] == ["0", "0", "+", "1", "1"]
    assert out["exact"] is True


def test_npy_and_online(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    probs = json.loads(ICML.read_text())["input"]["classifier_output_frames_by_classes"]
    npy = tmp_path / "p.npy"
    np.save(npy, np.asarray(probs))
    rc = main(["gep-parse", "--grammar", str(_grammar(tmp_path)), "--probs", str(npy),
               "--classes", "0,1,+", "--online", "--prior"])
    assert rc == 0
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert [x["t"] for x in lines] == [0, 1, 2, 3, 4]
    assert lines[2]["prefix"] == ["0", "+"]  # online: a prefix may end
    assert set(lines[0]["next"]) == {"0", "1", "+"}
    assert abs(sum(lines[0]["next"].values()) - 1.0) < 1e-9


def test_bad_inputs_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.pcfg"
    bad.write_text("R -> '0' [0.5]\n", encoding="utf-8")
    assert main(["gep-parse", "--grammar", str(bad), "--probs", str(ICML)]) == 2
    assert "sum to 0.5" in capsys.readouterr().err
    probs = tmp_path / "p.json"
    probs.write_text("[[0.5, 0.5]]", encoding="utf-8")
    assert main(["gep-parse", "--grammar", str(_grammar(tmp_path)), "--probs", str(probs),
                 "--classes", "0,1,+"]) == 2
    assert "2 classes" in capsys.readouterr().err


def test_bench_smoke(tmp_path: Path) -> None:
    report = bench_gep.run((60,), baseline_frames=3, max_nodes=256)
    (row,) = report.rows
    assert row.frames == 60
    assert row.online_p50_us > 0 and row.scratch_p50_us > 0
    assert row.sentence_len >= 1
    assert "ratio" in bench_gep.format_table(report)
    assert json.loads(bench_gep.to_json(report))["rows"][0]["frames"] == 60


def test_gesture_stream_follows_the_grammar() -> None:
    from hrc.gep import builtin_grammar, parse, parse_grammar  # noqa: PLC0415

    g = parse_grammar(builtin_grammar("gestures"))
    y = bench_gep.gesture_stream(80, g, seed=1, peak=0.9)
    assert np.allclose(y.sum(axis=1), 1.0)
    r = parse(g, y, prior=True)
    assert r.sentence[0] == "stand"
    assert list(r.labels) == list(np.argmax(y, axis=1))
