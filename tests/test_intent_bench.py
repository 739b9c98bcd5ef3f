import json
import sys

from hrc.bench import inference


def test_small_run_agrees_and_formats(monkeypatch):
    monkeypatch.setitem(sys.modules, "torch", None)  # import fails: the skip path
    report = inference.run(steps=30, warmup=5)
    names = [r.name for r in report.rows]
    assert names == ["onnxruntime io-binding 1 thread", "onnxruntime plain run 1 thread", "numpy"]
    assert all(r.max_diff < 1e-5 and r.p50_us > 0 for r in report.rows)
    assert report.n_params == 183_155
    table = inference.format_table(report)
    assert "skipped (torch not installed)" in table
    assert json.loads(inference.to_json(report))["steps"] == 30
