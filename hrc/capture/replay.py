"""Replay records at their recorded timing (after python-can's ``MessageSync``).

Each record is released at ``start + (t_rec - t_first - skipped) / speed``:
deadlines are absolute, measured from the release of the first record, so a
late wake-up shortens the next wait instead of delaying everything after it.
``skipped`` is the sum of the parts of recorded gaps beyond ``skip_gaps_s``.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import AsyncIterable, AsyncIterator, Callable, Iterable, Iterator

from hrc.capture.record import CaptureRecord


class _Schedule:
    """Maps recorded ns to release deadlines on a float-seconds clock."""

    __slots__ = ("_cap_ns", "_prev_ns", "_skipped_ns", "_speed", "_start", "_t_first")

    def __init__(self, speed: float, skip_gaps_s: float | None) -> None:
        if not (math.isfinite(speed) and speed > 0):
            raise ValueError(f"speed must be a positive finite number, got {speed}")
        if skip_gaps_s is not None and not (skip_gaps_s >= 0):
            raise ValueError(f"skip_gaps_s must be >= 0 or None, got {skip_gaps_s}")
        self._speed = speed
        self._cap_ns = None if skip_gaps_s is None else round(skip_gaps_s * 1e9)
        self._start = 0.0
        self._t_first = 0
        self._prev_ns: int | None = None
        self._skipped_ns = 0

    def deadline(self, t_ns: int, now: float) -> float:
        """Release time of the record stamped ``t_ns``; ``now`` anchors the first one."""
        if self._prev_ns is None:
            self._start, self._t_first = now, t_ns
        else:
            gap = t_ns - self._prev_ns
            if self._cap_ns is not None and gap > self._cap_ns:
                self._skipped_ns += gap - self._cap_ns
        self._prev_ns = t_ns
        # Integer ns until the last step, so long captures keep their precision.
        return self._start + (t_ns - self._t_first - self._skipped_ns) / 1e9 / self._speed


class RecordSync:
    """Iterate ``records``, sleeping so each is released at its recorded time.

    ``speed`` > 1 replays faster; ``skip_gaps_s`` caps every silence of the
    recording at that many (recorded) seconds; ``realtime=False`` yields as
    fast as possible. Records out of time order are released immediately.
    ``clock`` and ``sleep`` are injectable for tests.
    """

    def __init__(
        self,
        records: Iterable[CaptureRecord],
        *,
        realtime: bool = True,
        speed: float = 1.0,
        skip_gaps_s: float | None = None,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        _Schedule(speed, skip_gaps_s)  # validate now rather than on first iteration
        self.records = records
        self.realtime = realtime
        self.speed = speed
        self.skip_gaps_s = skip_gaps_s
        self._clock = clock
        self._sleep = sleep

    def __iter__(self) -> Iterator[CaptureRecord]:
        if not self.realtime:
            yield from self.records
            return
        schedule = _Schedule(self.speed, self.skip_gaps_s)
        clock, sleep = self._clock, self._sleep
        for record in self.records:
            now = clock()
            delay = schedule.deadline(record.t_ns, now) - now
            if delay > 0:
                sleep(delay)
            yield record


async def _aiter(
    records: Iterable[CaptureRecord] | AsyncIterable[CaptureRecord],
) -> AsyncIterator[CaptureRecord]:
    if isinstance(records, AsyncIterable):
        async for record in records:
            yield record
    else:
        for record in records:
            yield record


async def areplay(
    records: Iterable[CaptureRecord] | AsyncIterable[CaptureRecord],
    *,
    realtime: bool = True,
    speed: float = 1.0,
    skip_gaps_s: float | None = None,
) -> AsyncIterator[CaptureRecord]:
    """``RecordSync`` for asyncio: same deadlines, on the running loop's clock."""
    schedule = _Schedule(speed, skip_gaps_s)
    loop = asyncio.get_running_loop()
    async for record in _aiter(records):
        if realtime:
            now = loop.time()
            delay = schedule.deadline(record.t_ns, now) - now
            if delay > 0:
                await asyncio.sleep(delay)
        yield record
