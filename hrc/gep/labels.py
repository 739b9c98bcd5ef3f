"""Frame labels for a chosen sentence: a Viterbi pass, O(|sentence| x T).

The references recover labels with an O(T^2) table of segment sums per class; the
best segmentation of a fixed sentence only needs, per frame, "stay in symbol i"
or "enter symbol i from i-1" (vectorised over the symbols).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from hrc.errors import ConfigError
from hrc.gep.columns import NEG_INF, FloatArray


def viterbi_labels(
    logy: FloatArray, sentence: Sequence[int]
) -> tuple[list[int], list[int], float]:
    """(label per frame, last frame of each symbol, log score of that segmentation).

    Ties go to the earlier segment boundary, as the references' ``compute_labels``."""
    n_frames = logy.shape[0]
    n = len(sentence)
    if n == 0 or n > n_frames:
        raise ConfigError(f"cannot label {n_frames} frames with a sentence of {n} symbols")
    ks = np.asarray(sentence, dtype=np.intp)
    entered = np.zeros((n_frames, n), dtype=bool)  # symbol i began at this frame
    v = np.full(n, NEG_INF)
    v[0] = logy[0, ks[0]]
    entered[0, 0] = True
    for t in range(1, n_frames):
        enter = np.concatenate(([NEG_INF], v[:-1]))
        take = enter > v  # strict: a tie keeps the earlier boundary
        v = np.where(take, enter, v) + logy[t, ks]
        entered[t] = take
    score = float(v[-1])
    labels = [0] * n_frames
    ends = [0] * n
    i = n - 1
    ends[i] = n_frames - 1
    for t in range(n_frames - 1, -1, -1):
        labels[t] = int(ks[i])
        if entered[t, i] and i > 0:
            i -= 1
            ends[i] = t - 1
    return labels, ends, score
