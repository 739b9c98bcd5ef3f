"""The thesis glove over a serial port, on asyncio (pyserial-asyncio-fast).

``SerialGloveLink.run()`` opens the port, writes ``b"1"`` to start the stream,
and feeds every read to a ``GloveFramer`` with the read's arrival time, taken
first thing in ``data_received`` (one call is one read). When the port goes
away (unplug, radio drop) or cannot be opened, it retries with exponential
backoff (by default 0.05 s doubling to 1 s, so a replugged glove streams again
within about a second); each new connection is a new stream, so the framer is
flushed on disconnect and reset on reconnect, and ``b"1"`` is sent again. The
port is opened in a worker thread (pyserial's open blocks) and all reads are
event driven: nothing blocks the loop.

Clocks: frame times are ``time.monotonic()`` seconds (never step, so the
framer's silence and period arithmetic holds). The optional capture stores
each read as a pcap record of link type 147 whose ``t_ns`` is wall-clock
nanoseconds: the Unix time when the link was made, advanced by the monotonic
clock. So captures line up with other logs, yet the intervals in the file are
exactly those the framer saw, and replaying the capture frames it the same.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable

import serial_asyncio_fast

from hrc.capture import LINKTYPE_USER0, PcapngWriter, PcapWriter
from hrc.capture.open import open_writer
from hrc.glove.config import SerialLinkConfig
from hrc.glove.framer import GloveFramer
from hrc.glove.message import START_BYTE, GloveFrame
from hrc.glove.source import FrameCallback, GloveSource, Reconnect


class _ReadProtocol(asyncio.Protocol):
    """Hands each read, stamped on arrival, to the link."""

    def __init__(self, link: SerialGloveLink, lost: asyncio.Future[Exception | None]) -> None:
        self._link = link
        self.lost = lost
        self.transport: asyncio.Transport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        assert isinstance(transport, asyncio.Transport)
        self.transport = transport

    def data_received(self, data: bytes) -> None:
        t_ns = time.monotonic_ns()  # first: this is the read's arrival time
        self._link._on_read(bytes(data), t_ns)

    def connection_lost(self, exc: Exception | None) -> None:
        if not self.lost.done():
            self.lost.set_result(exc)


class SerialGloveLink(GloveSource):
    """A serial glove with reconnection and optional capture (module docstring)."""

    def __init__(
        self,
        config: SerialLinkConfig,
        on_frame: FrameCallback,
        *,
        on_read: Callable[[int, bytes], None] | None = None,
    ) -> None:
        self.config = config
        self._on_frame = on_frame
        # Sees every read (monotonic ns, bytes) before the framer: session captures.
        self._on_read_hook = on_read
        self._framer = GloveFramer()
        self._tick_handle: asyncio.TimerHandle | None = None
        self._stopping = asyncio.Event()
        self._transport: asyncio.Transport | None = None
        self._writer: PcapWriter | PcapngWriter | None = None
        self._error: BaseException | None = None
        self._running = False
        # Capture stamps: Unix time at creation advanced by the monotonic clock.
        self._epoch_ns = time.time_ns() - time.monotonic_ns()
        #: The last reason the port could not be opened or was lost (for logs).
        self.last_error: str | None = None
        self._c = dict.fromkeys(("opens", "open_failures", "disconnects", "reads", "bytes"), 0)

    @property
    def connected(self) -> bool:
        return self._transport is not None

    @property
    def counters(self) -> dict[str, int]:
        return {**self._c, **self._framer.counters.as_dict()}

    def stop(self) -> None:
        self._stopping.set()
        if self._transport is not None:
            self._transport.close()

    async def run(self) -> None:
        """Stream until ``stop()``.

        Raises what ``on_frame`` raised, if it did, and ``TransportError`` when
        ``give_up_after_s`` passes without a connection.
        """
        if self._running:
            raise RuntimeError("run() is already running")
        self._running = True
        cfg = self.config
        if cfg.capture_path is not None:
            # pcap or pcapng, as the name says (a name that says neither is refused)
            self._writer = open_writer(cfg.capture_path, [LINKTYPE_USER0])
        retry = Reconnect(cfg.backoff_initial_s, cfg.backoff_max_s, cfg.give_up_after_s)
        try:
            while not self._stopping.is_set():
                if await self._session():
                    retry.succeeded()
                else:
                    retry.failed(f"{cfg.port}: {self.last_error}")
                if self._error is not None:
                    raise self._error
                if self._stopping.is_set():
                    break
                await retry.wait(self._stopping)
        finally:
            self._running = False
            if self._writer is not None:
                self._writer.close()
                self._writer = None

    async def _session(self) -> bool:
        """One connection, from open to loss; False if the port did not open."""
        loop = asyncio.get_running_loop()
        lost: asyncio.Future[Exception | None] = loop.create_future()
        try:
            transport, _ = await serial_asyncio_fast.create_serial_connection(
                loop,
                lambda: _ReadProtocol(self, lost),
                self.config.port,
                baudrate=self.config.baudrate,
            )
        except OSError as e:  # serial.SerialException is an OSError
            self._c["open_failures"] += 1
            self.last_error = str(e)
            return False
        self._c["opens"] += 1
        self._framer.reset()  # a new connection is a new byte stream
        self._transport = transport
        try:
            if self._stopping.is_set():
                transport.close()
            else:
                transport.write(START_BYTE)
            exc = await lost
        finally:
            if not lost.done():  # cancelled: do not leave the port open
                transport.close()
            self._transport = None
            # Decide what the bytes at hand can decide; the next stream starts afresh.
            self._deliver(self._framer.flush())
            if self._writer is not None:
                self._writer.flush()
        if not self._stopping.is_set():
            self._c["disconnects"] += 1
            self.last_error = str(exc) if exc is not None else "port closed"
        return True

    def _on_read(self, data: bytes, t_ns: int) -> None:
        self._c["reads"] += 1
        self._c["bytes"] += len(data)
        if self._writer is not None:
            self._writer.write((self._epoch_ns + t_ns, data))
        if self._on_read_hook is not None:
            self._on_read_hook(t_ns, data)
        self._deliver(self._framer.feed(data, t_ns / 1e9))
        if self._tick_handle is not None:
            self._tick_handle.cancel()
            self._tick_handle = None
        if self._framer.pending:
            # Frames held for the next read's evidence: a silence is evidence too.
            self._tick_handle = asyncio.get_running_loop().call_later(
                self._framer.silence_s, self._tick
            )

    def _tick(self) -> None:
        self._tick_handle = None
        self._deliver(self._framer.tick(time.monotonic_ns() / 1e9))

    def _deliver(self, frames: list[GloveFrame]) -> None:
        if self._error is not None:
            return
        for frame in frames:
            try:
                self._on_frame(frame)
            except Exception as e:  # noqa: BLE001 - re-raised from run()
                self._error = e
                if self._transport is not None:
                    self._transport.close()
                return
