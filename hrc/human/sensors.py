"""Generic BLE sensors: any GATT characteristic as extra channels (docs/dashboard.md).

The thesis' phone app read one float per sensor at 1-3 Hz; here each
``[[sensors]]`` table of the human config names a device (address or
advertised name), a service and a characteristic, and the ``struct`` format of
one sample (``"<f"``, ``"<hhh"``, ...). ``SampleDecoder`` (sans-IO) turns a
notification or a read into samples: a payload of k whole samples gives k,
anything else is counted and dropped, never guessed at; non-finite values are
counted and dropped too. ``BleSensor.run()`` connects with bleak, subscribes to
notifications (or, with ``rate_hz``, reads the characteristic at that rate when
it cannot notify) and reconnects with backoff, like the BLE glove link. Each
sample goes to ``on_sample(sensor_id, t_ns, values)``: the human daemon puts
it into the session capture (link type 149, ``hrc.human.sensor_record``) and
onto the dashboard. bleak is imported only when connecting; tests replace the
client at ``client_factory`` / ``find_device``.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import re
import struct
import time
import uuid
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Final, Literal

from hrc.glove.source import Reconnect

log = logging.getLogger("hrc.human.sensors")

#: struct codes that decode to numbers (no strings, bytes, pointers or bools).
_NUMERIC: Final = frozenset("bBhHiIlLqQnNefd")
_FORMAT_RE: Final = re.compile(r"^[<>!=@]?(\d*[a-zA-Z?])+$")
_ID_RE: Final = re.compile(r"^[a-z0-9_-]{1,32}$")
#: Most values in one sample (a sample is one capture record and one stream row).
MAX_VALUES: Final[int] = 16
MAX_SAMPLE_BYTES: Final[int] = 512

OnSample = Callable[[str, int, tuple[float, ...]], None]


def check_uuid(name: str, value: str) -> None:
    """A full UUID or a 16-/32-bit short form (``"2a6e"``), as bleak accepts them."""
    v = value.strip().lower()
    if re.fullmatch(r"[0-9a-f]{4}|[0-9a-f]{8}", v):
        return
    try:
        uuid.UUID(v)
    except ValueError:
        raise ValueError(
            f"{name} must be a UUID or a 4/8-digit short form, got {value!r}"
        ) from None


def value_count(fmt: str) -> int:
    """How many numbers one sample of ``fmt`` holds (``ValueError`` for non-numeric codes)."""
    if not _FORMAT_RE.fullmatch(fmt):
        raise ValueError(f"format {fmt!r} is not a struct format such as '<f' or '<3h'")
    try:
        size = struct.calcsize(fmt)
    except struct.error as exc:
        raise ValueError(f"format {fmt!r}: {exc}") from None
    codes = [c for c in fmt.lstrip("<>!=@") if not c.isdigit()]
    bad = sorted({c for c in codes if c not in _NUMERIC and c != "x"})
    if bad:
        raise ValueError(
            f"format {fmt!r}: only numeric codes ({''.join(sorted(_NUMERIC))}), not {bad}"
        )
    if size == 0 or size > MAX_SAMPLE_BYTES:
        raise ValueError(f"format {fmt!r}: a sample must be 1..{MAX_SAMPLE_BYTES} bytes")
    return len(struct.unpack(fmt, bytes(size)))


@dataclass(frozen=True, slots=True)
class BleSensorConfig:
    """One ``[[sensors]]`` table: a GATT characteristic streamed as channels."""

    #: Channel id: the dashboard stream ``sensor.<id>`` and the capture records' name.
    id: str
    service: str
    characteristic: str
    #: ``struct`` format of one sample, e.g. ``"<f"`` (one little-endian float).
    format: str
    #: One name per value in a sample.
    values: tuple[str, ...]
    kind: Literal["ble"] = "ble"
    address: str | None = None
    name: str | None = None
    #: One unit per value (or none at all).
    units: tuple[str, ...] = ()
    #: None: notifications; a rate: read the characteristic this often instead.
    rate_hz: float | None = None
    scan_timeout_s: float = 10.0
    backoff_initial_s: float = 1.0
    backoff_max_s: float = 30.0
    n_values: int = field(init=False, default=0)

    def __post_init__(self) -> None:
        if not _ID_RE.fullmatch(self.id):
            raise ValueError(f"id must be 1-32 of a-z 0-9 _ -, got {self.id!r}")
        if (self.address is None) == (self.name is None):
            raise ValueError("address or name: give exactly one")
        check_uuid("service", self.service)
        check_uuid("characteristic", self.characteristic)
        n = value_count(self.format)
        if n > MAX_VALUES:
            raise ValueError(f"format {self.format!r} has {n} values, at most {MAX_VALUES}")
        object.__setattr__(self, "n_values", n)
        if len(self.values) != n:
            raise ValueError(
                f"values must name each of the {n} values of format {self.format!r},"
                f" got {list(self.values)}"
            )
        if len(set(self.values)) != n or not all(_ID_RE.fullmatch(v) for v in self.values):
            raise ValueError(
                f"values must be distinct names of a-z 0-9 _ -, got {list(self.values)}"
            )
        if self.units and len(self.units) != n:
            raise ValueError(f"units must have one entry per value ({n}) or be empty")
        if self.rate_hz is not None and not 0.01 <= self.rate_hz <= 100.0:
            raise ValueError(f"rate_hz must be in [0.01, 100] Hz, got {self.rate_hz}")
        if not 0 < self.scan_timeout_s <= 120:
            raise ValueError(f"scan_timeout_s must be in (0, 120] s, got {self.scan_timeout_s}")
        if not 0 < self.backoff_initial_s <= self.backoff_max_s:
            raise ValueError("backoff_initial_s must be in (0, backoff_max_s]")

    @property
    def device(self) -> str:
        return self.address or self.name or ""


@dataclass(slots=True)
class DecoderCounters:
    payloads: int = 0
    samples: int = 0
    bad_length: int = 0
    non_finite: int = 0

    def as_dict(self) -> dict[str, int]:
        return {
            "payloads": self.payloads,
            "samples": self.samples,
            "bad_length": self.bad_length,
            "non_finite": self.non_finite,
        }


class SampleDecoder:
    """Payload bytes -> samples of ``fmt`` (module docstring); sans-IO."""

    def __init__(self, fmt: str) -> None:
        self.n_values = value_count(fmt)
        self._struct = struct.Struct(fmt)
        self.size = self._struct.size
        self.counters = DecoderCounters()

    def decode(self, data: bytes | bytearray) -> list[tuple[float, ...]]:
        c = self.counters
        c.payloads += 1
        if not data or len(data) % self.size:
            c.bad_length += 1
            return []
        out = []
        for vals in self._struct.iter_unpack(data):
            sample = tuple(float(v) for v in vals)
            if all(math.isfinite(v) for v in sample):
                out.append(sample)
            else:
                c.non_finite += 1
        c.samples += len(out)
        return out


class BleSensor:
    """One sensor's connection loop (module docstring)."""

    def __init__(
        self,
        config: BleSensorConfig,
        on_sample: OnSample,
        *,
        client_factory: Callable[..., Any] | None = None,
        find_device: Callable[[BleSensorConfig], Awaitable[Any]] | None = None,
        clock: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        self.config = config
        self._on_sample = on_sample
        self._client_factory = client_factory
        self._find_device = find_device
        self._clock = clock
        self.decoder = SampleDecoder(config.format)
        self._stopping = asyncio.Event()
        self.last_error: str | None = None
        self._c = dict.fromkeys(("connects", "connect_failures", "disconnects", "read_errors"), 0)

    @property
    def counters(self) -> dict[str, int]:
        return {**self._c, **self.decoder.counters.as_dict()}

    def stop(self) -> None:
        self._stopping.set()

    def feed(self, data: bytes | bytearray) -> None:
        """A notification or a read: stamp it now, decode, deliver each sample."""
        t = self._clock()
        for sample in self.decoder.decode(data):
            self._on_sample(self.config.id, t, sample)

    def on_notify(self, _sender: Any, data: bytearray) -> None:
        self.feed(data)

    async def run(self) -> None:
        """Until ``stop()``: connect, stream, reconnect with backoff (never gives up:
        an extra sensor must not stop the daemon)."""
        cfg = self.config
        retry = Reconnect(cfg.backoff_initial_s, cfg.backoff_max_s, None)
        while not self._stopping.is_set():
            if await self._session():
                retry.succeeded()
            if self._stopping.is_set():
                break
            await retry.wait(self._stopping)

    async def _default_find(self, cfg: BleSensorConfig) -> Any:
        from bleak import BleakScanner  # noqa: PLC0415 (only when a sensor is configured)

        if cfg.address is not None:
            return await BleakScanner.find_device_by_address(
                cfg.address, timeout=cfg.scan_timeout_s
            )
        return await BleakScanner.find_device_by_name(cfg.device, timeout=cfg.scan_timeout_s)

    async def _session(self) -> bool:
        """One connection, from scan to loss; False if it could not be made."""
        cfg = self.config
        lost = asyncio.Event()
        stopper = asyncio.ensure_future(self._stopping.wait())
        try:
            try:
                device = await (self._find_device or self._default_find)(cfg)
                if device is None:
                    raise LookupError(f"sensor {cfg.id}: device {cfg.device!r} not found")
                factory = self._client_factory
                if factory is None:
                    from bleak import BleakClient  # noqa: PLC0415

                    factory = BleakClient
                client = factory(device, disconnected_callback=lambda _c: lost.set())
                await client.connect()
            except Exception as exc:  # noqa: BLE001 - bleak raises many types; all mean "retry"
                self._c["connect_failures"] += 1
                self.last_error = f"{type(exc).__name__}: {exc}"
                return False
            self._c["connects"] += 1
            try:
                if cfg.rate_hz is None:
                    await client.start_notify(cfg.characteristic, self.on_notify)
                    await asyncio.wait(
                        {stopper, asyncio.ensure_future(lost.wait())},
                        return_when=asyncio.FIRST_COMPLETED,
                    )
                else:
                    await self._poll(client, cfg.rate_hz, lost)
            except Exception as exc:  # noqa: BLE001 - a lost link mid-call: reconnect
                self.last_error = f"{type(exc).__name__}: {exc}"
            finally:
                with contextlib.suppress(Exception):
                    await client.disconnect()
            if not self._stopping.is_set():
                self._c["disconnects"] += 1
            return True
        finally:
            stopper.cancel()

    async def _poll(self, client: Any, rate_hz: float, lost: asyncio.Event) -> None:
        period = 1.0 / rate_hz
        next_t = time.monotonic()
        while not (self._stopping.is_set() or lost.is_set()):
            try:
                data = await client.read_gatt_char(self.config.characteristic)
            except Exception:
                self._c["read_errors"] += 1
                raise
            self.feed(bytes(data))
            next_t = max(next_t + period, time.monotonic())
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._stopping.wait(), next_t - time.monotonic())


class SensorSet:
    """Every configured sensor, run as background tasks beside the daemon's sources."""

    def __init__(
        self,
        configs: Sequence[BleSensorConfig],
        on_sample: OnSample,
        **kwargs: Any,
    ) -> None:
        self.sensors = [BleSensor(c, on_sample, **kwargs) for c in configs]
        self._tasks: list[asyncio.Task[None]] = []

    def start(self) -> None:
        for s in self.sensors:
            self._tasks.append(asyncio.create_task(s.run(), name=f"sensor-{s.config.id}"))

    async def stop(self) -> None:
        for s in self.sensors:
            s.stop()
        for t in self._tasks:
            with contextlib.suppress(asyncio.TimeoutError, asyncio.CancelledError, Exception):
                await asyncio.wait_for(t, 2.0)
        self._tasks.clear()

    def counters(self) -> dict[str, int]:
        return {f"{s.config.id}_{k}": v for s in self.sensors for k, v in s.counters.items()}
