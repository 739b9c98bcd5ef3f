"""The dashboard's data hub (sans-IO): bounded ring buffers per stream, decimated
deltas at the display rate, and CSV export.

The daemons append samples from their data paths: one row into a preallocated
numpy ring per call, no allocation, no JSON (O(1), about a microsecond). The web
side asks, at the display rate, for what arrived since its cursor
(``delta``), decimated to a point budget, and for CSV of the last N seconds
(``csv``); only those calls build Python lists and text. Memory is fixed at
construction: ``capacity`` rows per stream, so a stream keeps
``min(history_s, capacity / rate)`` seconds.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Final

import numpy as np
import numpy.typing as npt

#: Events (decisions, explanation records) kept for late-joining browsers.
MAX_EVENTS: Final[int] = 500
_NAME_CHARS: Final = frozenset("abcdefghijklmnopqrstuvwxyz0123456789_.-")


def _check_name(name: str, what: str) -> None:
    if not name or not set(name) <= _NAME_CHARS or len(name) > 64:
        raise ValueError(f"{what} {name!r}: use 1-64 of a-z 0-9 _ . -")


class Stream:
    """One time series: a timestamp and ``len(columns)`` numbers per row."""

    def __init__(self, name: str, columns: Sequence[str], *, capacity: int, unit: str = "") -> None:
        _check_name(name, "stream name")
        if not columns:
            raise ValueError(f"stream {name}: needs at least one column")
        if len(set(columns)) != len(columns):
            raise ValueError(f"stream {name}: duplicate column names {list(columns)}")
        if capacity < 2:
            raise ValueError(f"stream {name}: capacity must be >= 2, got {capacity}")
        self.name = name
        self.columns = tuple(columns)
        self.unit = unit
        self.capacity = capacity
        self._buf: npt.NDArray[np.float64] = np.full((capacity, 1 + len(columns)), np.nan)
        #: Rows ever appended; row k (0-based) sits at ``k % capacity`` while kept.
        self.count = 0

    def append(self, t_s: float, values: Sequence[float] | npt.ArrayLike) -> None:
        """One row at ``t_s`` (Unix seconds); ``values`` has one number per column."""
        row = self._buf[self.count % self.capacity]
        row[0] = t_s
        row[1:] = values
        self.count += 1

    @property
    def oldest(self) -> int:
        """Sequence number of the oldest row still kept."""
        return max(0, self.count - self.capacity)

    def rows(self, start: int, stop: int | None = None) -> npt.NDArray[np.float64]:
        """Rows ``[start, stop)`` by sequence number (clipped to what is kept), in order."""
        stop = self.count if stop is None else min(stop, self.count)
        start = max(start, self.oldest)
        if start >= stop:
            return self._buf[:0]
        i, j = start % self.capacity, stop % self.capacity
        if i < j or j == 0:
            return self._buf[i : j or self.capacity]
        return np.concatenate((self._buf[i:], self._buf[:j]))

    def since(self, t_from: float) -> npt.NDArray[np.float64]:
        """Rows with a timestamp >= ``t_from`` (rows are appended in time order)."""
        kept = self.rows(self.oldest)
        k = int(np.searchsorted(kept[:, 0], t_from, side="left"))
        return kept[k:]

    def last(self) -> npt.NDArray[np.float64] | None:
        return None if self.count == 0 else self._buf[(self.count - 1) % self.capacity]


def decimate(rows: npt.NDArray[np.float64], budget: int) -> npt.NDArray[np.float64]:
    """At most ``budget`` rows, evenly strided, always keeping the newest."""
    n = len(rows)
    if n <= budget:
        return rows
    if budget <= 1:
        return rows[-1:]
    idx = np.round(np.linspace(0, n - 1, budget)).astype(np.int64)
    return rows[idx]


def _json_rows(rows: npt.NDArray[np.float64]) -> list[list[float | None]]:
    # JSON has no NaN: a missing value (an unseen marker, no data yet) is null.
    plain: list[list[float]] = rows.tolist()
    if not np.isnan(rows).any():
        return plain  # type: ignore[return-value]  # list is invariant; no None in it
    return [[None if math.isnan(v) else v for v in r] for r in plain]


@dataclass(frozen=True, slots=True)
class Event:
    seq: int
    t_s: float
    kind: str
    data: dict[str, Any]


class Hub:
    """Streams, events and panel state of one daemon's dashboard."""

    def __init__(self, *, history_s: float = 600.0) -> None:
        self.history_s = history_s
        self.streams: dict[str, Stream] = {}
        self._events: deque[Event] = deque(maxlen=MAX_EVENTS)
        self._event_seq = 0
        #: Panel state, replaced by the daemon's feed at the display rate.
        self.state: dict[str, Any] = {}

    def add_stream(
        self, name: str, columns: Sequence[str], *, rate_hz: float, unit: str = ""
    ) -> Stream:
        """A stream sized for ``history_s`` at up to ``rate_hz`` rows per second."""
        if name in self.streams:
            raise ValueError(f"stream {name!r} already exists")
        if not (math.isfinite(rate_hz) and 0 < rate_hz <= 10_000):
            raise ValueError(f"stream {name}: rate_hz must be in (0, 10000], got {rate_hz}")
        cap = max(2, math.ceil(self.history_s * rate_hz))
        s = Stream(name, columns, capacity=cap, unit=unit)
        self.streams[name] = s
        return s

    def event(self, t_s: float, kind: str, data: dict[str, Any]) -> None:
        """A rare event (a decision, an explanation record): kept whole, JSON-ready."""
        self._event_seq += 1
        self._events.append(Event(self._event_seq, t_s, kind, data))

    def events_since(self, seq: int) -> list[Event]:
        return [e for e in self._events if e.seq > seq]

    @property
    def event_seq(self) -> int:
        return self._event_seq

    def meta(self) -> dict[str, Any]:
        return {
            "history_s": self.history_s,
            "streams": {
                n: {"columns": list(s.columns), "unit": s.unit, "capacity": s.capacity}
                for n, s in self.streams.items()
            },
        }

    # -- the display side ----------------------------------------------------------

    def cursors(self) -> dict[str, int]:
        """Cursors at "now": a delta from them holds only what arrives later."""
        return {n: s.count for n, s in self.streams.items()}

    def delta(
        self, cursors: dict[str, int], budget: int
    ) -> tuple[dict[str, list[list[float | None]]], dict[str, int]]:
        """Rows of each stream since its cursor, at most ``budget`` per stream, and
        the new cursors. A stream missing from ``cursors`` starts at its oldest row."""
        out: dict[str, list[list[float | None]]] = {}
        new: dict[str, int] = {}
        for name, s in self.streams.items():
            start = cursors.get(name, s.oldest)
            rows = s.rows(start)
            new[name] = s.count
            if len(rows):
                out[name] = _json_rows(decimate(rows, budget))
        return out, new

    def backlog(self, seconds: float, budget: int) -> dict[str, list[list[float | None]]]:
        """The last ``seconds`` of each stream (for a browser that just connected)."""
        out: dict[str, list[list[float | None]]] = {}
        for name, s in self.streams.items():
            last = s.last()
            if last is None:
                continue
            out[name] = _json_rows(decimate(s.since(float(last[0]) - seconds), budget))
        return out

    def window_rows(
        self, name: str, seconds: float, *, now_s: float | None = None
    ) -> npt.NDArray[np.float64]:
        """A copy of the last ``seconds`` of stream ``name`` (before ``now_s``, default:
        its newest row), cheap enough for the loop; format it with ``format_csv``."""
        s = self.streams[name]
        last = s.last()
        end = now_s if now_s is not None else (float(last[0]) if last is not None else 0.0)
        rows = s.since(end - seconds) if math.isfinite(seconds) else s.rows(s.oldest)
        return np.array(rows, copy=True)

    def csv(self, name: str, seconds: float, *, now_s: float | None = None) -> str:
        """The last ``seconds`` of stream ``name`` as CSV text."""
        return format_csv(self.streams[name].columns, self.window_rows(name, seconds, now_s=now_s))


def format_csv(columns: Sequence[str], rows: npt.NDArray[np.float64]) -> str:
    """``t_unix_s`` (6 decimals) and the columns (9 significant digits; empty = no value)."""
    out = [",".join(("t_unix_s", *columns)) + "\n"]
    for r in rows.tolist():
        vals = ("" if math.isnan(v) else f"{v:.9g}" for v in r[1:])
        out.append(f"{r[0]:.6f}," + ",".join(vals) + "\n")
    return "".join(out)
