"""Percentile summaries for benchmark tables."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def summary(values: Sequence[float]) -> dict[str, float]:
    """p50/p99/max (and count) of ``values``; NaN when empty."""
    if not values:
        nan = float("nan")
        return {"n": 0, "p50": nan, "p99": nan, "max": nan}
    a = np.asarray(values, dtype=np.float64)
    return {
        "n": int(a.size),
        "p50": float(np.percentile(a, 50)),
        "p99": float(np.percentile(a, 99)),
        "max": float(a.max()),
    }
