"""A bad network as a sans-IO model: datagrams in with a time, datagrams out when due.

Seeded (``random.Random``), so a failing run replays exactly. Every fault the
model applies is counted, so a test can check the receiver's counters against
what really happened on the way:

- loss: independent (``loss``) or in bursts (Gilbert-Elliott: ``burst_enter`` is
  the chance per datagram that a loss burst starts, ``burst_mean`` its mean length);
- an outage: ``blackout(start_ns, end_ns)`` drops everything in the window;
- duplication: the copy follows the original after ``dup_delay_s``;
- reordering: a datagram is held back by ``reorder_delay_s`` (later ones overtake it);
- delay and jitter: every datagram waits ``delay_s`` plus uniform ``[0, jitter_s]``
  (jitter alone may reorder too; a reorder is counted only when it is forced);
- garbage: with probability ``garbage`` per datagram, a burst of ``garbage_burst``
  hostile datagrams (random bytes, truncated or corrupted copies) goes out with it.
"""

from __future__ import annotations

import heapq
import math
import random
from collections import Counter
from dataclasses import dataclass, field

from hrc.errors import ConfigError


@dataclass(frozen=True)
class FaultSpec:
    """What the network does to each datagram (probabilities are per datagram)."""

    loss: float = 0.0
    burst_enter: float = 0.0
    burst_mean: float = 5.0
    duplicate: float = 0.0
    dup_delay_s: float = 0.0005
    reorder: float = 0.0
    reorder_delay_s: float = 0.03
    delay_s: float = 0.0
    jitter_s: float = 0.0
    garbage: float = 0.0
    garbage_burst: int = 5

    def __post_init__(self) -> None:
        for name in ("loss", "burst_enter", "duplicate", "reorder", "garbage"):
            p = getattr(self, name)
            if not (math.isfinite(p) and 0.0 <= p <= 1.0):
                raise ConfigError(f"{name} must be a probability in [0, 1], got {p}")
        for name in ("dup_delay_s", "reorder_delay_s", "delay_s", "jitter_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= 60.0):
                raise ConfigError(f"{name} must be 0..60 s, got {v}")
        if not (math.isfinite(self.burst_mean) and self.burst_mean >= 1.0):
            raise ConfigError(f"burst_mean must be >= 1, got {self.burst_mean}")
        if not 1 <= self.garbage_burst <= 1000:
            raise ConfigError(f"garbage_burst must be 1..1000, got {self.garbage_burst}")

    @property
    def clean(self) -> bool:
        return self == FaultSpec()


def garbage_datagram(rng: random.Random, like: bytes) -> bytes:
    """A hostile datagram: never equal to ``like`` (so it can never be a valid copy)."""
    kind = rng.randrange(4)
    # Never empty: asyncio silently drops an empty sendto, which would skew the counts.
    if kind == 0 or len(like) < 2:  # random bytes, sizes a datagram may have
        out = rng.randbytes(rng.choice((1, 3, 4, 16, 24, 123, 124, 125, 1048, 1500)))
    elif kind == 1:  # truncated
        out = like[: rng.randrange(1, len(like))]
    elif kind == 2:  # a few bits flipped anywhere (header, body or trailer)
        buf = bytearray(like)
        for _ in range(rng.randint(1, 4)):
            buf[rng.randrange(len(buf))] ^= 1 << rng.randrange(8)
        out = bytes(buf)
    else:  # extra bytes appended
        out = like + rng.randbytes(rng.randint(1, 64))
    if out == like:  # bit flips that cancelled out
        out = like + b"\x00"
    return out


@dataclass(order=True)
class _Pending:
    due_ns: int
    order: int
    data: bytes = field(compare=False)


class FaultModel:
    """``push(data, now_ns)`` then ``pop_due(now_ns)``; ``next_due_ns()`` for a timer."""

    def __init__(self, spec: FaultSpec | None = None, seed: int = 0) -> None:
        self.spec = spec or FaultSpec()
        self.rng = random.Random(seed)
        self.counters: Counter[str] = Counter()
        self._heap: list[_Pending] = []
        self._order = 0
        self._in_burst = False
        self._blackouts: list[tuple[int, int]] = []

    def blackout(self, start_ns: int, end_ns: int) -> None:
        """Drop every datagram pushed in ``[start_ns, end_ns)`` (a link outage)."""
        if end_ns <= start_ns:
            raise ConfigError("a blackout must end after it starts")
        self._blackouts.append((start_ns, end_ns))

    def _lost(self, now_ns: int) -> str:
        s, rng = self.spec, self.rng
        if any(a <= now_ns < b for a, b in self._blackouts):
            return "dropped_blackout"
        if self._in_burst:
            # Geometric burst length with the configured mean.
            self._in_burst = rng.random() >= 1.0 / s.burst_mean
            return "dropped_burst"
        if s.burst_enter and rng.random() < s.burst_enter:
            self._in_burst = rng.random() >= 1.0 / s.burst_mean
            return "dropped_burst"
        if s.loss and rng.random() < s.loss:
            return "dropped"
        return ""

    def _schedule(self, due_ns: int, data: bytes) -> None:
        self._order += 1
        heapq.heappush(self._heap, _Pending(due_ns, self._order, data))

    def push(self, data: bytes, now_ns: int) -> None:
        """One datagram arriving at the relay at ``now_ns``."""
        s, rng, c = self.spec, self.rng, self.counters
        c["in"] += 1
        if s.garbage and rng.random() < s.garbage:
            c["garbage_bursts"] += 1
            for _ in range(s.garbage_burst):
                self._schedule(now_ns, garbage_datagram(rng, data))
                c["garbage"] += 1
        why = self._lost(now_ns)
        if why:
            c[why] += 1
            return
        due = now_ns + round(s.delay_s * 1e9)
        if s.jitter_s:
            due += round(rng.uniform(0.0, s.jitter_s) * 1e9)
        if s.reorder and rng.random() < s.reorder:
            due += round(s.reorder_delay_s * 1e9)
            c["held_back"] += 1
        self._schedule(due, data)
        c["passed"] += 1
        if s.duplicate and rng.random() < s.duplicate:
            self._schedule(due + round(s.dup_delay_s * 1e9), data)
            c["duplicated"] += 1

    def pop_due(self, now_ns: int) -> list[bytes]:
        """Datagrams to send now, in due order."""
        out: list[bytes] = []
        while self._heap and self._heap[0].due_ns <= now_ns:
            out.append(heapq.heappop(self._heap).data)
        self.counters["out"] += len(out)
        return out

    def next_due_ns(self) -> int | None:
        return self._heap[0].due_ns if self._heap else None

    def flush(self) -> list[bytes]:
        """Everything still held, in due order (the end of a run)."""
        return self.pop_due(1 << 62)

    def __len__(self) -> int:
        return len(self._heap)
