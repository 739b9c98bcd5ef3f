"""Replay a session capture through the daemon, deterministically.

Glove reads (147) and mocap frames (148) are fed in the capture's own order and
on its clock: each glove read goes through a fresh ``GloveFramer`` exactly as
it did live, and each mocap sample is stamped with its record's time. So the
same capture gives the same FRAME payloads (all but the send timestamp) on
every run, at recorded timing or as fast as possible.
"""

from __future__ import annotations

import asyncio
import dataclasses
import os
from collections.abc import Callable

from hrc.capture import LINKTYPE_USER0, LINKTYPE_USER1, CaptureRecord, areplay, open_capture
from hrc.errors import DecodeError
from hrc.glove.framer import GloveFramer
from hrc.glove.message import GloveFrame
from hrc.glove.source import GloveSource
from hrc.mocap.record import decode_mocap_record
from hrc.mocap.sample import MocapSample


class SessionReplay(GloveSource):
    """A glove-and-mocap source for ``HumanDaemon`` that reads one capture."""

    def __init__(
        self,
        path: str | os.PathLike[str],
        on_frame: Callable[[GloveFrame], None],
        on_sample: Callable[[MocapSample], None],
        *,
        realtime: bool = False,
        speed: float = 1.0,
        start: asyncio.Event | None = None,
    ) -> None:
        self.path = path
        self.on_frame = on_frame
        self.on_sample = on_sample
        self.realtime = realtime
        self.speed = speed
        # As fast as possible into the void helps no one: wait for a subscriber.
        self._start = start
        self.framer = GloveFramer()
        self._stop = asyncio.Event()
        self._c = {"records": 0, "glove_reads": 0, "mocap_frames": 0, "bad_mocap": 0}

    @property
    def counters(self) -> dict[str, int]:
        return {**self._c, **self.framer.counters.as_dict()}

    def stop(self) -> None:
        self._stop.set()

    def _records(self) -> list[CaptureRecord]:
        wanted = (LINKTYPE_USER0, LINKTYPE_USER1)
        return [r for r in open_capture(self.path) if r.linktype in wanted]

    async def run(self) -> None:
        records = await asyncio.to_thread(self._records)
        if self._start is not None:
            waiter = asyncio.ensure_future(self._start.wait())
            stopper = asyncio.ensure_future(self._stop.wait())
            await asyncio.wait([waiter, stopper], return_when=asyncio.FIRST_COMPLETED)
            waiter.cancel()
            stopper.cancel()
        count = 0
        async for rec in areplay(records, realtime=self.realtime, speed=self.speed):
            if self._stop.is_set():
                break
            self._c["records"] += 1
            if rec.linktype == LINKTYPE_USER0:
                self._c["glove_reads"] += 1
                for fr in self.framer.feed(rec.data, rec.t_ns / 1e9):
                    self.on_frame(fr)
            else:
                try:
                    sample = decode_mocap_record(rec.data)
                except DecodeError:
                    self._c["bad_mocap"] += 1
                    continue
                self._c["mocap_frames"] += 1
                self.on_sample(dataclasses.replace(sample, t_ns=rec.t_ns))
            count += 1
            if not self.realtime and count % 256 == 0:
                await asyncio.sleep(0)  # let the socket and CONTROL run
        for fr in self.framer.flush():
            self.on_frame(fr)
