"""Absolute-deadline sleep: never early, fallback works, setup never raises."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from hrc.robot.servo import clock


@pytest.mark.parametrize("absolute", [True, False])
def test_sleep_until_never_early(absolute: bool):
    for _ in range(20):
        deadline = clock.monotonic_ns() + 1_000_000
        clock.sleep_until(deadline, absolute=absolute)
        assert clock.monotonic_ns() >= deadline


def test_past_deadline_returns_at_once():
    now = clock.monotonic_ns()
    clock.sleep_until(now - 10_000_000)
    assert clock.monotonic_ns() - now < 5_000_000


def test_linux_uses_clock_nanosleep():
    if sys.platform.startswith("linux"):
        assert clock.ABSOLUTE_SLEEP


def test_monotonic_clock_object():
    c = clock.MonotonicClock(spin_ns=100_000)
    d = c.now_ns() + 500_000
    c.sleep_until(d)
    assert c.now_ns() >= d


def test_realtime_setup_reports_without_raising():
    # In a child: SCHED_FIFO and mlockall must not leak into the test process.
    code = (
        "import json; from hrc.robot.servo.clock import realtime_setup;"
        "print(json.dumps(realtime_setup(priority=1, cpu=0)))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=30, check=True
    )
    report = json.loads(out.stdout)
    assert set(report) == {"clock", "sched_fifo", "affinity", "mlockall"}
    assert all(isinstance(report[k], bool) for k in ("sched_fifo", "affinity", "mlockall"))
