"""Scoring a framer's output against ground truth (tests and the framing benchmark).

A *false frame* is one whose pressures no message sent in the preceding
``horizon_s`` had (the sample captures' definition). *Recall* is the share of
intact messages matched by an order-preserving alignment of frames to intact
messages in which a frame may match a message sent at most ``horizon_s``
before it.
"""

from __future__ import annotations

import bisect
from collections.abc import Sequence
from dataclasses import dataclass

from hrc.glove.link_model import SentMessage


@dataclass(frozen=True, slots=True)
class Score:
    frames: int
    intact: int
    matched_intact: int
    false_frames: int
    #: True values emitted more often than sent (a message framed twice).
    duplicates: int
    #: Frames of bursts the link corrupted identically in both copies (undetectable).
    forged_frames: int = 0

    @property
    def recall(self) -> float:
        return self.matched_intact / self.intact if self.intact else 1.0


def score_frames(
    frames: Sequence[tuple[tuple[int, ...], float]],
    messages: Sequence[SentMessage],
    *,
    horizon_s: float = 0.2,
) -> Score:
    """``frames``: (pressures, time of the read that completed it), in output order."""
    sent_t = [m.t_sent for m in messages]
    pairs: list[tuple[int, int]] = []
    false_frames = 0
    forged = 0
    for i, (p, t) in enumerate(frames):
        lo = bisect.bisect_left(sent_t, t - horizon_s)
        hi = bisect.bisect_right(sent_t, t)
        ks = [k for k in range(lo, hi) if messages[k].pressures == tuple(p)]
        if not ks:
            if any(messages[k].forged == tuple(p) for k in range(lo, hi)):
                forged += 1
            else:
                false_frames += 1
        # Align against intact messages only: a damaged one cannot be framed, and
        # letting it match would shift a static run's alignment by one.
        ks = [k for k in ks if messages[k].intact]
        # Within one frame, later messages first so a frame matches at most one (LIS trick).
        pairs.extend((i, k) for k in reversed(ks))
    matched = _longest_chain(pairs)
    matched_intact = len(matched)
    intact = sum(1 for m in messages if m.intact)
    duplicates = len(frames) - false_frames - forged - len(matched)
    return Score(len(frames), intact, matched_intact, false_frames, max(0, duplicates), forged)


def _longest_chain(pairs: list[tuple[int, int]]) -> list[int]:
    """Message indices of a longest chain strictly increasing in both coordinates.

    ``pairs`` is sorted by frame index, message indices descending within a frame.
    """
    tails: list[int] = []  # smallest message index ending a chain of each length
    tail_pair: list[int] = []
    parent: list[int] = [-1] * len(pairs)
    for n, (_, k) in enumerate(pairs):
        pos = bisect.bisect_left(tails, k)
        if pos == len(tails):
            tails.append(k)
            tail_pair.append(n)
        else:
            tails[pos] = k
            tail_pair[pos] = n
        parent[n] = tail_pair[pos - 1] if pos else -1
    out: list[int] = []
    n = tail_pair[-1] if tail_pair else -1
    while n >= 0:
        out.append(pairs[n][1])
        n = parent[n]
    out.reverse()
    return out
