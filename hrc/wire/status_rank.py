"""Which counters of a ``status`` matter most (SPEC.md 5.3, "Ranking").

Both daemons answer ``status_request`` with dozens of counters, more than one
datagram holds. ``rank_counters`` orders them so that what an operator must see
comes first, in the first part of a split answer and at the top of
``hrc-human status`` / ``hrc-robot status``:

1. health: faults and whether the servo path is alive (``fault``, ``servo_why``);
2. security: bad datagrams by reason, bad trailers (MAC), replays, unknown
   senders, denied or refused requests, the security mode;
3. loss: lost, late, dropped (taps, dashboard, mocap), missed, stalls, errors,
   failures, resyncs, gaps;
4. everything else (rates, totals, gauges, latencies).

Within a class the daemon's own order is kept. Zero-valued counters (the integer
0, or an empty string: nothing to report) are folded behind all others, in the
same class order: a one-datagram answer drops them first. Floats are
measurements (a glove rate of 0.0 Hz is news) and bools are states
(``servo_alive = false`` is news): neither is folded.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Final

from hrc.wire.control import Scalar

#: Class names in rank order (``counter_class`` returns an index into this).
CLASSES: Final[tuple[str, ...]] = ("health", "security", "loss", "other")

# A counter belongs to the first class one of whose words is a word of its name
# (names are split at "_", "." and "-"): "control_rx_bad_bad_trailer" -> security.
_WORDS: Final[tuple[frozenset[str], ...]] = (
    frozenset({"fault", "alive", "why"}),
    frozenset(
        {
            "security",
            "bad",
            "mac",
            "replay",
            "unknown",
            "denied",
            "refused",
            "forged",
            "unexpected",
            "invalid",
            "auth",
        }
    ),
    frozenset(
        {
            "lost",
            "loss",
            "late",
            "drop",
            "drops",
            "dropped",
            "missed",
            "misses",
            "stall",
            "stalls",
            "skipped",
            "gaps",
            "errors",
            "failed",
            "failures",
            "discarded",
            "rejected",
            "resyncs",
            "overruns",
            "timeouts",
            "limited",
            "expired",
            "stale",
            "disconnects",
            "reconnects",
            "ambiguous",
            "uncalibrated",
        }
    ),
)
_SPLIT: Final = re.compile(r"[^a-z0-9]+")


def counter_class(name: str) -> int:
    """The rank class of a counter name: an index into ``CLASSES``."""
    words = set(_SPLIT.split(name.lower()))
    for k, vocab in enumerate(_WORDS):
        if words & vocab:
            return k
    return len(_WORDS)


def is_zero(value: Scalar) -> bool:
    """Nothing to report: the integer 0 or an empty string (not 0.0, not False)."""
    return (type(value) is int and value == 0) or value == ""


def rank_counters(counters: Mapping[str, Scalar]) -> dict[str, Scalar]:
    """``counters`` in rank order: non-zero by class, then zeros by class (stable)."""
    order = sorted(
        enumerate(counters.items()),
        key=lambda e: (is_zero(e[1][1]), counter_class(e[1][0]), e[0]),
    )
    return {k: v for _, (k, v) in order}


__all__ = ["CLASSES", "counter_class", "is_zero", "rank_counters"]
