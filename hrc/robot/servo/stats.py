"""Per-tick servo measurements with fixed-size log-scale histograms.

Recording indexes a preallocated array, so a 250 Hz loop can run for hours
without its statistics growing or allocating arrays.
"""

from __future__ import annotations

import math

import numpy as np

BINS_PER_OCTAVE = 8  # ~9 % relative resolution
OCTAVES = 36  # 1 ns .. ~68 s
MISS_NS = 1_000_000  # a command more than 1 ms late is a deadline miss


class LogHistogram:
    """Counts of non-negative ns values in log2 bins; exact count, max and sum."""

    def __init__(self) -> None:
        self.counts = np.zeros(BINS_PER_OCTAVE * OCTAVES + 1, dtype=np.int64)
        self.n = 0
        self.max = 0
        self.total = 0

    def record(self, value_ns: int) -> None:
        v = max(int(value_ns), 0)
        # Bin 0 holds values below 1 ns; bin i >= 1 covers [2^((i-1)/B), 2^(i/B)).
        idx = 0 if v < 1 else 1 + int(math.log2(v) * BINS_PER_OCTAVE)
        self.counts[min(idx, self.counts.size - 1)] += 1
        self.n += 1
        self.total += v
        self.max = max(self.max, v)

    def percentile(self, q: float) -> float:
        """Upper edge of the bin holding the q-th percentile (ns), capped at max."""
        if self.n == 0:
            return math.nan
        rank = q / 100.0 * self.n
        cum = np.cumsum(self.counts)
        idx = int(np.searchsorted(cum, max(rank, 1e-9), side="left"))
        if idx >= self.counts.size - 1:
            edge = math.inf  # the overflow bin: only max is known
        else:
            edge = 0.0 if idx == 0 else 2.0 ** (idx / BINS_PER_OCTAVE)
        return min(edge, float(self.max))

    def summary_us(self) -> dict[str, float]:
        """n, p50, p99, p99.9, max and mean in microseconds."""
        us = 1e-3
        return {
            "n": float(self.n),
            "p50": self.percentile(50) * us,
            "p99": self.percentile(99) * us,
            "p99.9": self.percentile(99.9) * us,
            "max": self.max * us if self.n else math.nan,
            "mean": self.total / self.n * us if self.n else math.nan,
        }


class ServoStats:
    """What the loop measures on every tick."""

    def __init__(self, miss_ns: int = MISS_NS) -> None:
        self.miss_ns = miss_ns
        self.lateness = LogHistogram()
        self.period_error = LogHistogram()
        self.rtt = LogHistogram()
        self.ticks = 0
        self.misses = 0
        self.stalls = 0
        self.skipped_ticks = 0
        self.gripper_commands = 0

    def wake(self, lateness_ns: int) -> None:
        """One wake-up, ``lateness_ns`` after its deadline."""
        self.lateness.record(lateness_ns)
        if lateness_ns > self.miss_ns:
            self.misses += 1

    def command(self, period_error_ns: int | None, rtt_ns: int) -> None:
        """One servo command sent; ``period_error_ns`` against the grid spacing."""
        self.ticks += 1
        if period_error_ns is not None:
            self.period_error.record(abs(period_error_ns))
        self.rtt.record(rtt_ns)

    def stall(self, skipped: int) -> None:
        """Woke past ``skipped`` later deadlines: those ticks were not sent."""
        self.stalls += 1
        self.skipped_ticks += skipped

    def snapshot(self) -> dict[str, object]:
        return {
            "ticks": self.ticks,
            "deadline_misses": self.misses,
            "stalls": self.stalls,
            "skipped_ticks": self.skipped_ticks,
            "gripper_commands": self.gripper_commands,
            "lateness_us": self.lateness.summary_us(),
            "period_error_us": self.period_error.summary_us(),
            "rtt_us": self.rtt.summary_us(),
        }
