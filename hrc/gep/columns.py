"""The GEP recurrences over a classifier's frame probabilities, vectorised over frames.

For a prefix ``l = l^- k`` and log frame probabilities ``logy`` (T x C):

* parsing probability (``l`` ends exactly at frame t)
  ``p(l, t) = y[t, k] * (p(l, t-1) + a * p(l^-, t-1))``
* prefix probability (``l``'s last symbol has started by frame T-1)
  ``p(l... ) = sum_s a * p(l^-, s-1) * y[s, k]``

with ``p(eps, -1) = 1``, every other value at frame -1 zero, and ``a`` the grammar
prior ``p(k | l^-, G)`` (1 without the prior). Columns are logs indexed by frame
+ 1 (index 0 is frame -1).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
NEG_INF = -np.inf


def log_probs(probs: npt.ArrayLike, n_classes: int | None = None) -> FloatArray:
    """Validated log of a T x C probability matrix (zeros become -inf)."""
    from hrc.errors import ConfigError  # noqa: PLC0415

    a = np.asarray(probs, dtype=np.float64)
    if a.ndim != 2 or a.shape[0] == 0:
        raise ConfigError(f"probabilities must be a non-empty T x C matrix, got shape {a.shape}")
    if n_classes is not None and a.shape[1] != n_classes:
        raise ConfigError(f"probabilities have {a.shape[1]} classes, the grammar {n_classes}")
    if not np.all(np.isfinite(a)) or np.any(a < 0.0):
        raise ConfigError("probabilities must be finite and >= 0")
    with np.errstate(divide="ignore"):
        return np.log(a)


def _run_accumulate(start_terms: FloatArray, logy_k: FloatArray) -> FloatArray:
    """``out[t] = logsumexp_{s<=t} (start_terms[s] + sum_{s<u<=t} logy_k[u])``.

    Written as ``L[t] + logaddexp.accumulate(start - L)`` with L the cumulative log
    probability; frames where y is zero break a segment, so each run between
    them is accumulated on its own (no -inf - -inf)."""
    out = np.full(start_terms.shape, NEG_INF)
    finite = np.isfinite(logy_k)
    if finite.all():
        runs = [(0, len(logy_k))]
    else:
        edges = np.flatnonzero(np.diff(np.concatenate(([0], finite.astype(np.int8), [0]))))
        runs = list(zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True))
    for lo, hi in runs:
        cum = np.cumsum(logy_k[lo:hi])
        # start_terms already holds y[s]: subtract the cumulative sum up to s
        out[lo:hi] = cum + np.logaddexp.accumulate(start_terms[lo:hi] - cum)
    return out


def child_column(
    parent: FloatArray, logy_k: FloatArray, log_trans: float
) -> tuple[FloatArray, float]:
    """(column, log prefix probability) of ``l^- k`` from ``l^-``'s column (frames -1..T-1)."""
    n = len(logy_k)
    start = log_trans + parent[:n] + logy_k  # the last symbol starts at frame s
    col = np.empty(n + 1)
    col[0] = NEG_INF
    col[1:] = _run_accumulate(start, logy_k)
    m = start.max()
    pre = float(m + np.log(np.exp(start - m).sum())) if np.isfinite(m) else NEG_INF
    return col, pre


def root_column(n_frames: int) -> FloatArray:
    col = np.full(n_frames + 1, NEG_INF)
    col[0] = 0.0
    return col
