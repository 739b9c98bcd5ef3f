"""The RP2040 glove variant over BLE notifications (bleak).

Each notification of the glove's characteristic carries one message: 6 bytes
(``0xFF`` + five pressures) or, when the firmware keeps the serial habit of
sending everything twice, 12. BLE delivers notifications whole and checked
(link-layer CRC), so no byte-stream framing is needed: ``BleMessageDecoder``
only validates. Doubled: both copies must agree (and start with ``0xFF``);
single: the header must be ``0xFF``. Anything else is counted and dropped,
never guessed at. A notification that is dropped is one message lost, so the
next frame's ``missed`` counts them.

``BleGloveLink.run()`` finds the device (by address or advertised name),
connects, subscribes, and on disconnect or failure retries with exponential
backoff; the first frame of every connection has ``resync=True``. bleak is
imported when connecting, so importing this module never needs a BLE stack.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Awaitable
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any, TypeVar

from hrc.glove.config import BleLinkConfig
from hrc.glove.message import HEADER, MESSAGE_SIZE, GloveFrame
from hrc.glove.source import FrameCallback, GloveSource, Reconnect

if TYPE_CHECKING:
    from bleak import BleakClient

_T = TypeVar("_T")


@dataclass(slots=True)
class BleDecoderCounters:
    notifications: int = 0
    frames: int = 0
    bad_length: int = 0
    bad_header: int = 0
    #: Doubled notifications whose two copies differ.
    mismatched: int = 0
    #: Notifications dropped before frames were emitted (sum of ``missed``).
    missed: int = 0

    def as_dict(self) -> dict[str, int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


class BleMessageDecoder:
    """Validates one notification at a time (module docstring); sans-IO."""

    def __init__(self, *, duplicated: bool = True) -> None:
        self.duplicated = duplicated
        self.size = 2 * MESSAGE_SIZE if duplicated else MESSAGE_SIZE
        self.counters = BleDecoderCounters()
        self.reset()

    def reset(self) -> None:
        """A new connection: the next frame is a resync; counters stay."""
        self._resync = True
        self._dropped = 0
        self._offset = 0

    def decode(self, data: bytes | bytearray, t: float | None) -> GloveFrame | None:
        """The frame one notification carries, or ``None`` (and a counter) if invalid."""
        c = self.counters
        c.notifications += 1
        offset = self._offset
        self._offset += len(data)
        if len(data) != self.size:
            c.bad_length += 1
        elif data[0] != HEADER or (self.duplicated and data[MESSAGE_SIZE] != HEADER):
            c.bad_header += 1
        elif self.duplicated and data[:MESSAGE_SIZE] != data[MESSAGE_SIZE:]:
            c.mismatched += 1
        else:
            p = data[1:MESSAGE_SIZE]
            frame = GloveFrame(
                (p[0], p[1], p[2], p[3], p[4]), t, self._dropped, self._resync, offset
            )
            c.frames += 1
            c.missed += self._dropped
            self._resync = False
            self._dropped = 0
            return frame
        self._dropped += 1
        return None


class BleGloveLink(GloveSource):
    """A BLE glove with reconnection (module docstring)."""

    def __init__(self, config: BleLinkConfig, on_frame: FrameCallback) -> None:
        self.config = config
        self._on_frame = on_frame
        self.decoder = BleMessageDecoder(duplicated=config.duplicated)
        self._stopping = asyncio.Event()
        self._lost: asyncio.Event | None = None
        self._client: BleakClient | None = None
        self._running = False
        #: The last reason connecting failed or the link was lost (for logs).
        self.last_error: str | None = None
        self._c = dict.fromkeys(("connects", "connect_failures", "disconnects"), 0)

    @property
    def connected(self) -> bool:
        return self._client is not None

    @property
    def counters(self) -> dict[str, int]:
        return {**self._c, **self.decoder.counters.as_dict()}

    def stop(self) -> None:
        self._stopping.set()
        if self._lost is not None:
            self._lost.set()

    def on_notify(self, _sender: Any, data: bytearray) -> None:
        """bleak's notification callback: stamp, validate, deliver."""
        t = time.monotonic()  # first: the arrival time
        frame = self.decoder.decode(data, t)
        if frame is not None:
            self._on_frame(frame)

    async def run(self) -> None:
        """Stream until ``stop()``, reconnecting with backoff (``TransportError``
        once ``give_up_after_s`` passes without a connection)."""
        if self._running:
            raise RuntimeError("run() is already running")
        self._running = True
        cfg = self.config
        retry = Reconnect(cfg.backoff_initial_s, cfg.backoff_max_s, cfg.give_up_after_s)
        try:
            while not self._stopping.is_set():
                if await self._session():
                    retry.succeeded()
                elif not self._stopping.is_set():
                    retry.failed(f"{cfg.address or cfg.name}: {self.last_error}")
                if self._stopping.is_set():
                    break
                await retry.wait(self._stopping)
        finally:
            self._running = False

    async def _unless_stopped(self, aw: Awaitable[_T]) -> tuple[bool, _T | None]:
        """``(True, result)`` of ``aw``, or ``(False, None)`` if ``stop()`` came first."""
        task = asyncio.ensure_future(aw)
        stopper = asyncio.ensure_future(self._stopping.wait())
        try:
            await asyncio.wait({task, stopper}, return_when=asyncio.FIRST_COMPLETED)
        finally:
            stopper.cancel()
        if task.done():
            return True, task.result()
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
        return False, None

    async def _session(self) -> bool:
        """One connection, from scan to loss; False if it could not be made."""
        # Lazy: a host without a BLE stack can still import and use the rest.
        from bleak import BleakClient, BleakScanner  # noqa: PLC0415
        from bleak.exc import BleakError  # noqa: PLC0415

        cfg = self.config
        lost = asyncio.Event()
        self._lost = lost
        try:
            if cfg.address is not None:
                find = BleakScanner.find_device_by_address(cfg.address, timeout=cfg.scan_timeout_s)
            else:
                assert cfg.name is not None
                find = BleakScanner.find_device_by_name(cfg.name, timeout=cfg.scan_timeout_s)
            found, device = await self._unless_stopped(find)
            if not found:
                return False
            if device is None:
                raise BleakError(f"glove {cfg.address or cfg.name!r} not found")
            client = BleakClient(
                device,
                disconnected_callback=lambda _client: lost.set(),
                services=[cfg.service_uuid],
                timeout=cfg.connect_timeout_s,
            )
            connected, _ = await self._unless_stopped(client.connect())
            if not connected:
                await client.disconnect()
                return False
        except (BleakError, TimeoutError, OSError) as e:  # OSError: no adapter or D-Bus
            self._c["connect_failures"] += 1
            self.last_error = f"{type(e).__name__}: {e}"
            return False
        self._c["connects"] += 1
        self.decoder.reset()
        self._client = client
        try:
            await client.start_notify(cfg.characteristic_uuid, self.on_notify)
            await lost.wait()
        except (BleakError, TimeoutError, OSError) as e:
            self.last_error = f"{type(e).__name__}: {e}"
        finally:
            self._client = None
            self._lost = None
            if client.is_connected:
                try:
                    await client.disconnect()
                except (BleakError, TimeoutError, OSError) as e:
                    self.last_error = f"disconnect: {type(e).__name__}: {e}"
        if not self._stopping.is_set():
            self._c["disconnects"] += 1
        return True
