"""Log-scale histograms: bounded size, percentiles within one bin."""

from __future__ import annotations

import math

import numpy as np

from hrc.robot.servo.stats import BINS_PER_OCTAVE, LogHistogram, ServoStats


def test_percentiles_within_a_bin():
    h = LogHistogram()
    rng = np.random.default_rng(1)
    values = rng.lognormal(10, 1, 20_000).astype(np.int64)
    for v in values:
        h.record(int(v))
    ratio = 2 ** (1 / BINS_PER_OCTAVE)
    for q in (50, 99, 99.9):
        exact = float(np.percentile(values, q))
        assert exact / ratio <= h.percentile(q) <= exact * ratio * 1.001
    assert h.max == int(values.max())
    assert h.n == values.size


def test_size_fixed_and_extremes():
    h = LogHistogram()
    size = h.counts.size
    for v in (-5, 0, 1, 10**15):
        h.record(v)
    assert h.counts.size == size
    assert h.counts.sum() == 4
    assert h.percentile(100) == 10**15
    assert math.isnan(LogHistogram().percentile(50))


def test_snapshot_counts_misses_and_stalls():
    s = ServoStats()
    s.wake(100)
    s.wake(2_000_000)
    s.stall(3)
    s.command(None, 50_000)
    s.command(-20_000, 60_000)
    snap = s.snapshot()
    assert snap["deadline_misses"] == 1
    assert snap["stalls"] == 1 and snap["skipped_ticks"] == 3
    assert snap["ticks"] == 2
    lat = snap["lateness_us"]
    assert isinstance(lat, dict) and lat["max"] == 2000.0
    per = snap["period_error_us"]
    assert isinstance(per, dict) and per["n"] == 1
