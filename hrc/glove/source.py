"""Where glove frames come from: one interface over serial, BLE and replay.

In the spirit of python-can's ``Bus`` and bleak's client: a ``GloveSource`` is
made from a config, ``await source.run()`` delivers ``GloveFrame``s to the
``on_frame`` callback (on the event loop's thread) until ``stop()`` is called
or, for a replay, the capture ends, and ``counters`` says what happened.

``ReplayGloveSource`` feeds a recorded capture through the same ``GloveFramer``
code path the live links use, at recorded timing (``hrc.capture.areplay``) or
as fast as possible, so a session can be decoded again exactly as it was live.
"""

from __future__ import annotations

import asyncio
import contextlib
import importlib
import os
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Final

from hrc.capture import LINKTYPE_USER0, areplay, open_capture
from hrc.errors import TransportError
from hrc.glove.config import GloveSourceConfig, ReplayConfig
from hrc.glove.framer import GloveFramer
from hrc.glove.message import GloveFrame

FrameCallback = Callable[[GloveFrame], None]

# Records between yields to the loop when replaying as fast as possible.
_YIELD_EVERY: Final = 256


class Reconnect:
    """Exponential backoff between connection attempts, and when to give up.

    The delay starts at ``initial_s`` and doubles up to ``max_s``; a connection
    that was made resets it. ``failed()`` raises ``TransportError`` once there
    has been no connection for ``give_up_after_s`` (never, with ``None``).
    """

    def __init__(self, initial_s: float, max_s: float, give_up_after_s: float | None) -> None:
        self.initial_s = initial_s
        self.max_s = max_s
        self.give_up_after_s = give_up_after_s
        self.delay_s = initial_s
        self._t_ok = time.monotonic()

    def succeeded(self) -> None:
        """A connection was made (and has now ended)."""
        self.delay_s = self.initial_s
        self._t_ok = time.monotonic()

    def failed(self, what: str) -> None:
        limit = self.give_up_after_s
        if limit is not None and time.monotonic() - self._t_ok >= limit:
            raise TransportError(f"no connection for {limit:g} s: {what}")

    async def wait(self, stopping: asyncio.Event) -> None:
        """Sleep the current delay (or until ``stopping`` is set), then lengthen it."""
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(stopping.wait(), self.delay_s)
        self.delay_s = min(2 * self.delay_s, self.max_s)


class GloveSource(ABC):
    """A running supply of glove frames (module docstring)."""

    @abstractmethod
    async def run(self) -> None:
        """Deliver frames to the callback until ``stop()`` (or the end of the input)."""

    @abstractmethod
    def stop(self) -> None:
        """Ask ``run()`` to return soon; call from the loop's thread."""

    @property
    @abstractmethod
    def counters(self) -> dict[str, int]:
        """A snapshot of the source's counters (names are stable, for logs and metrics)."""


class ReplayGloveSource(GloveSource):
    """A glove capture's link-type-147 records, framed as a live link frames its reads.

    Frame times are the records' timestamps in seconds (the capture's clock).
    """

    def __init__(
        self,
        capture_path: str | os.PathLike[str],
        on_frame: FrameCallback,
        *,
        realtime: bool = True,
        speed: float = 1.0,
    ) -> None:
        self.capture_path = capture_path
        self.realtime = realtime
        self.speed = speed
        self._on_frame = on_frame
        self._framer = GloveFramer()
        self._stopping = asyncio.Event()
        self._c = {"records": 0, "skipped_records": 0, "bytes": 0}

    @classmethod
    def from_config(cls, config: ReplayConfig, on_frame: FrameCallback) -> ReplayGloveSource:
        return cls(config.capture_path, on_frame, realtime=config.realtime, speed=config.speed)

    async def run(self) -> None:
        framer = self._framer
        with open_capture(self.capture_path) as reader:
            async for record in areplay(reader, realtime=self.realtime, speed=self.speed):
                if self._stopping.is_set():
                    return
                c = self._c
                if record.linktype != LINKTYPE_USER0:
                    c["skipped_records"] += 1
                    continue
                c["records"] += 1
                c["bytes"] += len(record.data)
                self._deliver(framer.feed(record.data, record.t_ns / 1e9))
                if not self.realtime and c["records"] % _YIELD_EVERY == 0:
                    await asyncio.sleep(0)  # stay responsive at full speed
        self._deliver(framer.flush())

    def _deliver(self, frames: list[GloveFrame]) -> None:
        for frame in frames:
            self._on_frame(frame)

    def stop(self) -> None:
        self._stopping.set()

    @property
    def counters(self) -> dict[str, int]:
        return {**self._c, **self._framer.counters.as_dict()}


# kind -> (module, class), imported on first use as python-can does for its
# interfaces: those modules import this one, and "ble" brings in bleak.
_BACKENDS: Final[dict[str, tuple[str, str]]] = {
    "serial": ("hrc.glove.serial_link", "SerialGloveLink"),
    "ble": ("hrc.glove.ble_link", "BleGloveLink"),
}


def open_glove_source(config: GloveSourceConfig, on_frame: FrameCallback) -> GloveSource:
    """The source ``config.kind`` names: ``"serial"``, ``"ble"`` or ``"replay"``."""
    kind = getattr(config, "kind", None)
    if isinstance(config, ReplayConfig):
        return ReplayGloveSource.from_config(config, on_frame)
    if not isinstance(kind, str) or kind not in _BACKENDS:
        raise ValueError(f"unknown glove source kind {kind!r} (expected serial, ble or replay)")
    module, name = _BACKENDS[kind]
    source = getattr(importlib.import_module(module), name)(config, on_frame)
    assert isinstance(source, GloveSource)
    return source
