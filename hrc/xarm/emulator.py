"""The xArm controller emulator: the controller model behind real TCP servers.

``XArmEmulator`` runs in an asyncio loop: a control server (default port 502)
answering requests through ``XArmController``, and three report servers
(30001 normal, 30002 rich, 30003 real-time) streaming constant-length packets
at the controller's rates. ``EmulatorThread`` runs one in a background thread
for synchronous code such as tests that drive the unmodified xarm-python-sdk.

Ports 0 pick free ports; the bound ones are in ``ports`` (never a report port
equal to the control port + 1, which the SDK would take for port 503).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from types import TracebackType
from typing import TypeVar

from hrc.errors import HrcError, TransportError
from hrc.xarm.controller import CommandRecord, ControllerConfig, XArmController
from hrc.xarm.sdk_ports import XArmPorts
from hrc.xarm.wire import ReportKind, RequestFramer

log = logging.getLogger(__name__)

T = TypeVar("T")

DEFAULT_HOST = "127.0.0.1"
READ_SIZE = 4096


@dataclass(frozen=True)
class EmulatorConfig:
    """Where the emulator listens and how fast it reports."""

    host: str = DEFAULT_HOST
    ports: XArmPorts = field(default_factory=XArmPorts)
    normal_hz: float = 5.0
    rich_hz: float = 5.0  # the SDK flags gaps over 205 ms on this port
    real_hz: float = 100.0
    controller: ControllerConfig = field(default_factory=ControllerConfig)

    def __post_init__(self) -> None:
        if min(self.normal_hz, self.rich_hz, self.real_hz) <= 0:
            raise HrcError("report rates must be > 0")

    @staticmethod
    def free_ports(
        controller: ControllerConfig | None = None, host: str = DEFAULT_HOST
    ) -> EmulatorConfig:
        """Every port 0 (the OS picks free ones): what tests use."""
        return EmulatorConfig(
            host=host, ports=XArmPorts(0, 0, 0, 0), controller=controller or ControllerConfig()
        )

    def hz(self, kind: ReportKind) -> float:
        return {
            ReportKind.NORMAL: self.normal_hz,
            ReportKind.RICH: self.rich_hz,
            ReportKind.REAL: self.real_hz,
        }[kind]


class XArmEmulator:
    """Control and report servers around one ``XArmController``."""

    def __init__(self, config: EmulatorConfig | None = None) -> None:
        self.config = config or EmulatorConfig()
        self.controller = XArmController(self.config.controller)
        self.framing_errors: Counter[str] = Counter()
        self.connections = 0  # accepted, all ports together
        self._servers: list[asyncio.Server] = []
        self._writers: set[asyncio.StreamWriter] = set()
        self._tasks: set[asyncio.Task[None]] = set()
        self._ports: XArmPorts | None = None

    @property
    def ports(self) -> XArmPorts:
        if self._ports is None:
            raise HrcError("the emulator is not started")
        return self._ports

    async def __aenter__(self) -> XArmEmulator:
        await self.start()
        return self

    async def __aexit__(
        self, et: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None
    ) -> None:
        await self.close()

    async def start(self) -> XArmPorts:
        cfg = self.config
        want = cfg.ports
        if want.control:
            want.check()
        try:
            control = await self._listen(self._serve_control, want.control)
            bound = {
                ReportKind.NORMAL: want.normal,
                ReportKind.RICH: want.rich,
                ReportKind.REAL: want.real,
            }
            got: dict[ReportKind, int] = {}
            for kind, port in bound.items():
                got[kind] = await self._listen_report(kind, port, control)
        except OSError as exc:
            await self.close()
            raise TransportError(f"cannot listen on {cfg.host}: {exc}") from exc
        self._ports = XArmPorts(
            control, got[ReportKind.NORMAL], got[ReportKind.RICH], got[ReportKind.REAL]
        )
        self._ports.check()
        log.info("xArm emulator on %s: %s", cfg.host, self._ports.as_dict())
        return self._ports

    async def close(self) -> None:
        """Stop listening, close every connection and wait for the handlers."""
        for s in self._servers:
            s.close()
        self.drop_connections()
        tasks = list(self._tasks)
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        for s in self._servers:
            with contextlib.suppress(Exception):
                await s.wait_closed()
        self._servers.clear()

    @property
    def open_connections(self) -> int:
        """Client connections not closed yet: one is closed only after all it sent was read."""
        return len(self._writers)

    def drop_connections(self) -> int:
        """Close every client connection now (the servers keep listening); the
        number closed. For fault-injection tests: the SDK sees the controller go."""
        n = 0
        for w in list(self._writers):
            if not w.is_closing():
                n += 1
            w.close()
        self._writers.clear()
        return n

    def inject_error(self, code: int) -> None:
        self.controller.inject_error(code)

    def inject_warning(self, code: int) -> None:
        self.controller.inject_warning(code)

    # --- servers ---------------------------------------------------------------

    async def _listen(
        self,
        handler: Callable[[asyncio.StreamReader, asyncio.StreamWriter], object],
        port: int,
    ) -> int:
        server = await asyncio.start_server(handler, self.config.host, port)  # type: ignore[arg-type]
        self._servers.append(server)
        return int(server.sockets[0].getsockname()[1])

    async def _listen_report(self, kind: ReportKind, port: int, control: int) -> int:
        async def handler(r: asyncio.StreamReader, w: asyncio.StreamWriter) -> None:
            await self._serve_report(kind, r, w)

        got = await self._listen(handler, port)
        if port == 0 and got in (control, control + 1):
            # The SDK would take control + 1 for port 503: pick another free port.
            wrong = self._servers.pop()
            got = await self._listen(handler, 0)
            wrong.close()
        return got

    def _track(self, w: asyncio.StreamWriter) -> asyncio.Task[None] | None:
        self.connections += 1
        self._writers.add(w)
        task = asyncio.current_task()
        if task is not None:
            self._tasks.add(task)
        return task

    def _untrack(self, w: asyncio.StreamWriter, task: asyncio.Task[None] | None) -> None:
        self._writers.discard(w)
        if task is not None:
            self._tasks.discard(task)
        w.close()

    async def _serve_control(
        self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter
    ) -> None:
        task = self._track(writer)
        framer = RequestFramer(errors=self.framing_errors)
        try:
            while True:
                data = await reader.read(READ_SIZE)
                if not data:
                    break
                t_ns = time.monotonic_ns()  # arrival time of every request in this read
                for req in framer.feed(data):
                    reply = self.controller.handle(req, t_ns)
                    delay = self.controller.reply_delay_s()
                    if delay > 0:
                        await asyncio.sleep(delay)
                    writer.write(reply)
                await writer.drain()
        except (ConnectionError, OSError):
            pass  # the client went away mid-request: nothing to answer
        except asyncio.CancelledError:
            # close() cancels us; ending normally keeps asyncio's server callback
            # from raising CancelledError out of task.exception() (Python 3.11).
            pass
        finally:
            self._untrack(writer, task)

    async def _serve_report(
        self, kind: ReportKind, reader: asyncio.StreamReader, writer: asyncio.StreamWriter
    ) -> None:
        del reader  # the SDK never writes on report ports
        task = self._track(writer)
        loop = asyncio.get_running_loop()
        period = 1.0 / self.config.hz(kind)
        deadline = loop.time()
        try:
            while not writer.is_closing():
                writer.write(self.controller.report(kind, time.monotonic_ns()))
                await writer.drain()
                # Absolute deadlines keep the rate; after a stall, skip rather than burst.
                deadline = max(deadline + period, loop.time())
                await asyncio.sleep(deadline - loop.time())
        except (ConnectionError, OSError):
            pass
        except asyncio.CancelledError:
            pass  # close() cancels us; see _serve_control
        finally:
            self._untrack(writer, task)


class EmulatorThread:
    """An ``XArmEmulator`` on its own event loop in a daemon thread.

    ``with EmulatorThread(EmulatorConfig.free_ports()) as emu:`` starts it and
    waits until it listens; ``emu.ports`` are the bound ports; ``emu.call(fn)``
    runs ``fn(controller)`` on the emulator's loop (the only safe way to touch
    the controller from another thread) and returns its result.
    """

    def __init__(self, config: EmulatorConfig | None = None, start_timeout_s: float = 5.0) -> None:
        self.emulator = XArmEmulator(config)
        self._timeout = start_timeout_s
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="xarm-emulator", daemon=True)

    def __enter__(self) -> EmulatorThread:
        self.start()
        return self

    def __exit__(
        self, et: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.stop()

    @property
    def ports(self) -> XArmPorts:
        return self.emulator.ports

    def start(self) -> XArmPorts:
        self._thread.start()
        if not self._ready.wait(self._timeout):
            raise TransportError("the xArm emulator did not start in time")
        if self._error is not None:
            raise self._error
        return self.ports

    def stop(self, timeout_s: float = 5.0) -> None:
        loop, stop = self._loop, self._stop
        if loop is not None and stop is not None and not loop.is_closed():
            with contextlib.suppress(RuntimeError):  # the loop already ended
                loop.call_soon_threadsafe(stop.set)
        self._thread.join(timeout_s)

    def call(self, fn: Callable[[XArmController], T], timeout_s: float = 2.0) -> T:
        loop = self._loop
        if loop is None:
            raise HrcError("the emulator thread is not running")

        async def run() -> T:
            return fn(self.emulator.controller)

        return asyncio.run_coroutine_threadsafe(run(), loop).result(timeout_s)

    def inject_error(self, code: int) -> None:
        self.call(lambda c: c.inject_error(code))

    def inject_warning(self, code: int) -> None:
        self.call(lambda c: c.inject_warning(code))

    def drop_connections(self) -> int:
        loop = self._loop
        if loop is None:
            raise HrcError("the emulator thread is not running")

        async def run() -> int:
            return self.emulator.drop_connections()

        return asyncio.run_coroutine_threadsafe(run(), loop).result(2.0)

    def open_connections(self) -> int:
        """Client connections the emulator has not seen close yet."""
        loop = self._loop
        if loop is None:
            raise HrcError("the emulator thread is not running")

        async def run() -> int:
            return self.emulator.open_connections

        return asyncio.run_coroutine_threadsafe(run(), loop).result(2.0)

    def records(self) -> list[CommandRecord]:
        """A copy of the command recording so far."""
        return self.call(lambda c: list(c.records))

    def _run(self) -> None:
        try:
            asyncio.run(self._main())
        except BaseException as exc:  # noqa: BLE001 - handed to the thread that waits in start()
            self._error = exc
            self._ready.set()

    async def _main(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        try:
            await self.emulator.start()
        except (HrcError, OSError) as exc:
            self._error = exc
            self._ready.set()
            return
        self._ready.set()
        try:
            await self._stop.wait()
        finally:
            await self.emulator.close()
