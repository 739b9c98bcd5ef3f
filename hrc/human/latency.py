"""A bounded window of recent latencies for status reports (p50/p99/max)."""

from __future__ import annotations

from collections import deque


class LatencyWindow:
    def __init__(self, size: int = 4096) -> None:
        self._v: deque[int] = deque(maxlen=size)

    def add(self, ns: int) -> None:
        self._v.append(ns)

    def summary_us(self) -> dict[str, float]:
        if not self._v:
            return {}
        v = sorted(self._v)
        n = len(v)

        def pct(q: float) -> float:
            return v[min(n - 1, round(q * (n - 1)))] / 1e3

        return {"p50_us": pct(0.5), "p99_us": pct(0.99), "max_us": v[-1] / 1e3}
