"""bench servo: a short run of both loops, the table, the JSON, the cyclictest parser."""

from __future__ import annotations

import json

import pytest
from conftest import require_tool

from hrc.bench import servo

CYCLICTEST_OUT = """# /dev/cpu_dma_latency set to 0us
000000 000000
000001 000010
000002 000080
000003 000005
001500 000004
# Total: 000000099
# Min Latencies: 00001
# Avg Latencies: 00002
# Max Latencies: 01500
# Histogram Overflows: 00001
"""


def test_short_run_table_and_json():
    r = servo.run(0.2)
    ours, thesis = r["loops"]
    assert thesis["commands"] == 50
    assert ours["commands"] >= 50  # plus a few ticks braking to rest
    assert ours["max_per_window"] == 1
    assert ours["lateness_us"] is not None and thesis["lateness_us"] is None
    table = servo.format_table(r)
    assert "absolute deadlines" in table and "thesis" in table
    assert json.loads(servo.to_json(r))["seconds"] == 0.2


def test_parse_cyclictest():
    s = servo.parse_cyclictest(CYCLICTEST_OUT)
    assert s["n"] == 100
    assert s["p50"] == 2
    assert s["max"] == 1500
    assert s["over_1ms_pct"] == 5.0
    assert s["p99.9"] == 1500  # inside the overflows: bounded by the max


def test_trajectory_inside_limits():
    traj = servo.trajectory(2.0)
    assert traj.shape == (500, 7)
    assert abs(traj[0, 0] - traj[1, 0]) < 1e-5  # starts at rest


@pytest.mark.slow
def test_host_comparison_interleaves_and_takes_ratios():
    require_tool("cyclictest")  # rt-tests: .ci/run installs it
    h = servo.host_comparison(rounds=2, slice_s=0.1)
    ours = h["ours_us"]
    assert ours["n"] >= 2 * 20  # every wake-up of both slices, approach ticks included
    assert 0 <= ours["p50"] <= ours["p99"] <= ours["p99.9"] <= ours["max"]
    assert "cyclictest_us" in h, h.get("cyclictest")
    host = h["cyclictest_us"]
    assert host["n"] == 2 * 25
    assert h["ratio_p99"] == pytest.approx(ours["p99"] / host["p99"])
    assert h["within_1_2x"] == (h["ratio_p99"] <= 1.2 and h["ratio_p99.9"] <= 1.2)
    assert "within 1.2x" in servo._host_lines(h)


def test_host_comparison_without_cyclictest_still_runs_every_round(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    calls: list[float] = []

    def missing(seconds: float) -> str:
        calls.append(seconds)
        return "cyclictest not found (apt-get install rt-tests)"

    monkeypatch.setattr(servo, "_cyclictest_samples", missing)
    h = servo.host_comparison(rounds=3, slice_s=0.1)
    assert len(calls) == 1  # asked once, then not again
    assert h["ours_us"]["n"] >= 3 * 20  # all three rounds of our loop
    assert "cyclictest_us" not in h
    assert "rt-tests" in h["cyclictest"]
