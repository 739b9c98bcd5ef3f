"""A glove on a pseudo-terminal, byte for byte like the thesis firmware.

The emulator opens a real pty and behaves as the Arduino sketch does: nothing
is sent until the host writes ``b"1"`` (other bytes are ignored), then every
period one message is written twice back to back (12 bytes in one write).
Deadlines are absolute (``start + k * period`` plus a little jitter), so a late
wake-up never shifts the messages after it. It plays a script
(``hrc.glove.script``), once or in a loop, or replays a recorded glove capture
at its recorded timing.

Faults: per-byte loss and bit flips, stalls (nothing is written for a while,
then everything due at once, as a stalled host or radio delivers it), garbage
bytes between bursts (``LinkFaults`` as ``hrc.glove.link_model`` defines them),
and ``unplug()``/``replug()``. Replugging opens a fresh pty, whose slave path
may differ, and the new glove waits for ``b"1"`` again (it was power-cycled);
with ``link_path`` a symlink follows the current slave and vanishes while
unplugged, as udev's ``/dev/hrc-glove`` does.

Ground truth: ``messages`` lists every message written, with the time it was
due and whether a fault touched its bytes (``SentMessage``). Not emulated: the
1 ms a burst takes on the wire at 115200 baud (a pty delivers a write at once).

Run it in the caller's event loop (``async with GloveEmulator(...) as emu``) or
on a thread of its own for synchronous code (``with GloveEmulator(...)``). An
emulator is used once.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import itertools
import os
import random
import signal
import termios
import threading
import tty
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Self, TypeVar

from hrc.capture import LINKTYPE_USER0, open_capture
from hrc.glove.config import GloveEmulatorConfig
from hrc.glove.link_model import LinkFaults, SentMessage
from hrc.glove.message import NOMINAL_PERIOD_S, START_BYTE, Pressures, encode_burst
from hrc.glove.script import grab_release, load_script

__all__ = ["GloveEmulator", "GloveEmulatorConfig", "serve"]

_T = TypeVar("_T")
# Messages in the default script of ``serve`` (~4 min, then it loops).
_DEFAULT_SCRIPT_LEN = 20_000


@dataclass(slots=True)
class _Session:
    """One plugged-in pty: the glove from power-on to unplug."""

    master: int
    slave: int
    path: str
    started: asyncio.Event = field(default_factory=asyncio.Event)
    task: asyncio.Task[None] | None = None


@dataclass(slots=True)
class _Pending:
    """Bytes held back by a stall, with the messages they carry."""

    data: bytearray = field(default_factory=bytearray)
    messages: list[SentMessage] = field(default_factory=list)


class GloveEmulator:
    """The thesis glove on a pty (module docstring).

    ``script`` is a finite iterable of 5-tuples (one per message); ``capture``
    a glove capture to replay instead (no ``messages`` ground truth then).
    Without either, nothing is sent. ``loop`` restarts the script or capture
    at its end; otherwise the glove goes silent and ``wait_finished`` returns.
    """

    def __init__(
        self,
        script: Iterable[Sequence[int]] | None = None,
        *,
        capture: str | os.PathLike[str] | None = None,
        period_s: float = NOMINAL_PERIOD_S,
        jitter_s: float = 0.0003,
        loop: bool = False,
        faults: LinkFaults | None = None,
        seed: int = 0,
        link_path: str | os.PathLike[str] | None = None,
        wait_for_start: bool = True,
        keep_messages: int | None = None,
    ) -> None:
        if script is not None and capture is not None:
            raise ValueError("give a script or a capture, not both")
        if not period_s > 0 or not 0 <= jitter_s < period_s / 2:
            raise ValueError(
                f"need period_s > 0 and 0 <= jitter_s < period_s/2, got {period_s}, {jitter_s}"
            )
        # Validated up front: a bad tuple must fail here, not inside the task.
        self._script: list[Pressures] = [
            _checked(p) for p in (script if script is not None else ())
        ]
        self._chunks = _load_chunks(capture) if capture is not None else []
        self.period_s = period_s
        self.jitter_s = jitter_s
        self.loop = loop
        self.faults = faults or LinkFaults()
        self.link_path = Path(link_path) if link_path is not None else None
        self.wait_for_start = wait_for_start
        # One stream per concern: byte damage must not depend on when (timing-
        # dependent) stall and garbage draws happen, nor timing on the faults.
        self._rng_bytes = random.Random(f"{seed}/bytes")
        self._rng_stalls = random.Random(f"{seed}/stalls")
        self._rng_garbage = random.Random(f"{seed}/garbage")
        self._rng_timing = random.Random(f"{seed}/timing")
        self._source = self._items()
        #: Every message written, in order (ground truth for scoring); only the
        #: newest ``keep_messages`` when that is set (an emulator running for days).
        self.messages: deque[SentMessage] = deque(maxlen=keep_messages)
        #: (start, end) of every stall, on the loop's (monotonic) clock.
        self.stalls: list[tuple[float, float]] = []
        self._counters: dict[str, int] = dict.fromkeys(
            (
                "messages",
                "messages_sent",
                "bytes_written",
                "bytes_lost",
                "bits_flipped",
                "bytes_dropped",
                "garbage_bytes",
                "stalls",
                "host_bytes",
                "starts",
                "plugs",
                "unplugs",
            ),
            0,
        )
        self._k = 0
        self._pending = _Pending()
        self._stall_until = -1.0
        self._next_stall = float("inf")
        self._next_garbage = float("inf")
        self._session: _Session | None = None
        self._loop_ref: asyncio.AbstractEventLoop | None = None
        self._closed = False
        self._finished = asyncio.Event()
        self._finished_flag = threading.Event()
        self._thread: threading.Thread | None = None
        self._thread_stop: asyncio.Event | None = None

    @classmethod
    def from_config(cls, config: GloveEmulatorConfig) -> GloveEmulator:
        script: list[Pressures] | None = None
        if config.script is not None:
            script = load_script(config.script, period_s=config.period_s)
        elif config.capture is None:
            script = grab_release(_DEFAULT_SCRIPT_LEN, config.seed, period_s=config.period_s)
        faults = LinkFaults(
            byte_loss=config.byte_loss,
            bit_flip=config.bit_flip,
            stall_rate_hz=config.stall_rate_hz,
            stall_s=config.stall_s,
            garbage_rate_hz=config.garbage_rate_hz,
        )
        return cls(
            script,
            capture=config.capture,
            period_s=config.period_s,
            jitter_s=config.jitter_s,
            loop=config.loop,
            faults=faults,
            seed=config.seed,
            link_path=config.link_path,
            wait_for_start=config.wait_for_start,
        )

    # -- state -----------------------------------------------------------------

    @property
    def path(self) -> str:
        """The current pty slave device (the path a host opens)."""
        if self._session is None:
            raise RuntimeError("the emulator is not plugged in")
        return self._session.path

    @property
    def plugged(self) -> bool:
        return self._session is not None

    @property
    def started(self) -> bool:
        """Whether the current glove has been started (got ``b"1"``)."""
        return self._session is not None and self._session.started.is_set()

    @property
    def counters(self) -> dict[str, int]:
        return dict(self._counters)

    # -- lifecycle ---------------------------------------------------------------

    async def start(self) -> None:
        """Plug in, in the running loop."""
        if self._loop_ref is not None or self._closed:
            raise RuntimeError("an emulator is started once")
        self._loop_ref = asyncio.get_running_loop()
        self._plug()

    async def aclose(self) -> None:
        """Unplug for good and remove the symlink."""
        if self._closed:
            return
        self._closed = True
        await self._unplug_and_wait()

    async def __aenter__(self) -> Self:
        await self.start()
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.aclose()

    def __enter__(self) -> Self:
        """Run on a thread with its own event loop (for synchronous callers)."""
        ready = concurrent.futures.Future[None]()
        self._thread = threading.Thread(
            target=asyncio.run,
            args=(self._thread_main(ready),),
            name="glove-emulator",
            daemon=True,
        )
        self._thread.start()
        try:
            ready.result(timeout=10)
        except BaseException:
            self._thread.join(timeout=10)
            raise
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        thread, loop, stop = self._thread, self._loop_ref, self._thread_stop
        if thread is None or loop is None or stop is None:
            return
        loop.call_soon_threadsafe(stop.set)
        thread.join(timeout=10)

    async def _thread_main(self, ready: concurrent.futures.Future[None]) -> None:
        self._thread_stop = asyncio.Event()
        try:
            await self.start()
        except BaseException as e:  # noqa: BLE001 - re-raised by __enter__
            ready.set_exception(e)
            return
        ready.set_result(None)
        try:
            await self._thread_stop.wait()
        finally:
            await self.aclose()

    async def wait_finished(self) -> None:
        """Return once the script or capture has been sent (never, with ``loop``)."""
        await self._finished.wait()

    def wait_finished_blocking(self, timeout: float | None = None) -> bool:
        """``wait_finished`` for threads other than the emulator's."""
        return self._finished_flag.wait(timeout)

    def unplug(self) -> None:
        """Pull the cable: close the pty (the host's reads fail) and remove the symlink."""
        self._in_loop(self._unplug)

    def replug(self) -> None:
        """Plug in again: a fresh pty, a glove that waits for ``b"1"`` again."""
        self._in_loop(self._plug)

    # -- the device ----------------------------------------------------------------

    def _in_loop(self, fn: Callable[[], _T]) -> _T:
        """Run ``fn`` on the emulator's loop thread and wait for it."""
        loop = self._loop_ref
        if loop is None or self._closed:
            raise RuntimeError("the emulator is not running")
        if self._thread is None or threading.current_thread() is self._thread:
            return fn()
        fut = concurrent.futures.Future[_T]()

        def call() -> None:
            try:
                fut.set_result(fn())
            except BaseException as e:  # noqa: BLE001 - re-raised in the caller's thread
                fut.set_exception(e)

        loop.call_soon_threadsafe(call)
        return fut.result(timeout=10)

    def _plug(self) -> None:
        if self._session is not None:
            raise RuntimeError("already plugged in")
        loop = self._loop_ref
        assert loop is not None
        master, slave = os.openpty()
        try:
            # Raw 8N1 at the firmware's baud rate (nominal: a pty has no wire speed).
            tty.setraw(slave)
            attrs = termios.tcgetattr(slave)
            attrs[4] = attrs[5] = termios.B115200
            termios.tcsetattr(slave, termios.TCSANOW, attrs)
            os.set_blocking(master, False)
            path = os.ttyname(slave)
            if self.link_path is not None:
                _point_link(self.link_path, path)
        except BaseException:
            os.close(master)
            os.close(slave)
            raise
        # The slave stays open here so the master never sees a hangup while the
        # host has the port closed (between its reconnect attempts).
        session = _Session(master, slave, path)
        self._session = session
        self._counters["plugs"] += 1
        self._pending = _Pending()
        self._stall_until = -1.0
        loop.add_reader(master, self._on_host_bytes, session)
        if not self.wait_for_start:
            session.started.set()
        session.task = loop.create_task(self._run(session), name="glove-emulator")

    def _unplug(self) -> asyncio.Task[None] | None:
        session = self._session
        if session is None:
            return None
        assert self._loop_ref is not None
        self._session = None
        self._counters["unplugs"] += 1
        self._loop_ref.remove_reader(session.master)
        if session.task is not None:
            session.task.cancel()
        os.close(session.master)
        os.close(session.slave)
        if self.link_path is not None:
            self.link_path.unlink(missing_ok=True)
        return session.task

    async def _unplug_and_wait(self) -> None:
        task = self._unplug()
        if task is not None:
            await asyncio.gather(task, return_exceptions=True)

    def _on_host_bytes(self, session: _Session) -> None:
        try:
            data = os.read(session.master, 1024)
        except BlockingIOError:
            return
        except OSError:
            data = b""
        if not data:
            # Cannot happen while we hold the slave; never spin on a dead fd.
            assert self._loop_ref is not None
            self._loop_ref.remove_reader(session.master)
            return
        self._counters["host_bytes"] += len(data)
        # The firmware's setup() loops until it reads '1'; later bytes are ignored.
        if not session.started.is_set() and START_BYTE in data:
            self._counters["starts"] += 1
            session.started.set()

    def _items(self) -> Iterator[tuple[float, Pressures | bytes]]:
        """(time since start, script message or captured read), forever with ``loop``."""
        if self._chunks:
            span = self._chunks[-1][0] + self.period_s
            for r in itertools.count() if self.loop else range(1):
                yield from ((r * span + t, data) for t, data in self._chunks)
        elif self._script:
            for r in itertools.count() if self.loop else range(1):
                n = len(self._script)
                for k, p in enumerate(self._script):
                    jitter = self._rng_timing.uniform(-self.jitter_s, self.jitter_s)
                    yield ((r * n + k) * self.period_s + jitter, p)

    async def _run(self, session: _Session) -> None:
        await session.started.wait()
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        f = self.faults
        self._next_stall = _next_event(self._rng_stalls, t0, f.stall_rate_hz)
        self._next_garbage = _next_event(self._rng_garbage, t0, f.garbage_rate_hz)
        # A replugged glove restarts its schedule; the script goes on where it was.
        first_t: float | None = None
        for t_item, item in self._source:
            if first_t is None:
                first_t = t_item
            await self._until(session, t0 + t_item - first_t)
            if isinstance(item, bytes):
                self._send(session, self._damage(item)[0], None)
            else:
                self._send_message(session, item)
        if self._pending.data:  # a stall outlasted the script: end it
            await self._until(session, self._stall_until)
            self._flush_pending(session)
        self._finished.set()
        self._finished_flag.set()

    async def _until(self, session: _Session, deadline: float) -> None:
        """Sleep to ``deadline``, ending stalls and writing garbage that fall before it."""
        loop = asyncio.get_running_loop()
        while True:
            stall_end = self._stall_until if self._pending.data else float("inf")
            t = min(deadline, stall_end, self._next_garbage)
            # sleep(0) still yields, so a late loop lets the host read between writes.
            await asyncio.sleep(max(0.0, t - loop.time()))
            if t == deadline:
                return
            if t == stall_end:
                self._flush_pending(session)
            else:
                self._send_garbage(session)

    def _send_message(self, session: _Session, p: Pressures) -> None:
        data, damaged = self._damage(encode_burst(p))
        assert self._loop_ref is not None
        msg = SentMessage(self._k, self._loop_ref.time(), p, not damaged)
        self._k += 1
        self._counters["messages"] += 1
        self._send(session, data, msg)

    def _send_garbage(self, session: _Session) -> None:
        rng, f = self._rng_garbage, self.faults
        data = bytes(rng.randrange(256) for _ in range(rng.randint(*f.garbage_len)))
        self._counters["garbage_bytes"] += len(data)
        self._next_garbage = _next_event(rng, self._next_garbage, f.garbage_rate_hz)
        self._send(session, data, None)

    def _send(self, session: _Session, data: bytes, msg: SentMessage | None) -> None:
        assert self._loop_ref is not None
        now = self._loop_ref.time()
        if now >= self._next_stall:
            lo, hi = self.faults.stall_s
            self._stall_until = now + self._rng_stalls.uniform(lo, hi)
            self._next_stall = _next_event(
                self._rng_stalls, self._stall_until, self.faults.stall_rate_hz
            )
            self._counters["stalls"] += 1
            self.stalls.append((now, self._stall_until))
        self._pending.data += data
        if msg is not None:
            self._pending.messages.append(msg)
        if now >= self._stall_until:
            self._flush_pending(session)

    def _flush_pending(self, session: _Session) -> None:
        pending, self._pending = self._pending, _Pending()
        if pending.data:
            self._write(session, bytes(pending.data))
        self.messages += pending.messages
        self._counters["messages_sent"] += len(pending.messages)

    def _write(self, session: _Session, data: bytes) -> None:
        try:
            n = os.write(session.master, data)
        except BlockingIOError:
            n = 0  # nobody is reading and the pty is full: the bytes are lost
        self._counters["bytes_written"] += n
        self._counters["bytes_dropped"] += len(data) - n

    def _damage(self, data: bytes) -> tuple[bytes, bool]:
        f, rng = self.faults, self._rng_bytes
        if not (f.byte_loss or f.bit_flip):
            return data, False
        out = bytearray()
        for b in data:
            if rng.random() < f.byte_loss:
                self._counters["bytes_lost"] += 1
                continue
            flip = 0
            if rng.random() < f.bit_flip:
                self._counters["bits_flipped"] += 1
                flip = 1 << rng.randrange(8)
            out.append(b ^ flip)
        return bytes(out), out != data


def _checked(p: Sequence[int]) -> Pressures:
    encode_burst(tuple(p))  # raises ValueError on a bad message
    return tuple(p)  # type: ignore[return-value]


def _next_event(rng: random.Random, t: float, rate_hz: float) -> float:
    return t + rng.expovariate(rate_hz) if rate_hz > 0 else float("inf")


def _load_chunks(path: str | os.PathLike[str]) -> list[tuple[float, bytes]]:
    """A capture's glove reads as (seconds since the first, bytes)."""
    with open_capture(path) as reader:
        records = [r for r in reader if r.linktype == LINKTYPE_USER0 and r.data]
    if not records:
        raise ValueError(f"{path}: no glove serial records (link type {LINKTYPE_USER0})")
    t0 = records[0].t_ns
    # Out-of-order stamps are sent at once, as areplay releases them.
    return [(max(0, r.t_ns - t0) / 1e9, r.data) for r in records]


def _point_link(link: Path, target: str) -> None:
    """Atomically make ``link`` a symlink to ``target`` (never clobbering a real file)."""
    if link.exists() and not link.is_symlink():
        raise FileExistsError(f"{link} exists and is not a symlink")
    tmp = link.with_name(f".{link.name}.{os.getpid()}.tmp")
    tmp.unlink(missing_ok=True)
    os.symlink(target, tmp)
    os.replace(tmp, link)


async def serve(config: GloveEmulatorConfig) -> None:
    """Run an emulator until SIGINT or SIGTERM, printing where it is.

    stdout gets ``pty: <slave path>`` and, with a link path, ``link: <path>``,
    flushed, so a script can read them before opening the port.
    """
    emu = GloveEmulator.from_config(config)
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    signals = (signal.SIGINT, signal.SIGTERM)
    for sig in signals:
        loop.add_signal_handler(sig, stop.set)
    try:
        async with emu:
            print(f"pty: {emu.path}", flush=True)
            if emu.link_path is not None:
                print(f"link: {emu.link_path}", flush=True)
            await stop.wait()
    finally:
        for sig in signals:
            loop.remove_signal_handler(sig)
