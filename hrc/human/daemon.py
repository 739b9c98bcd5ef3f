"""The human-side daemon: glove + mocap, concurrently, into pushed FRAME datagrams.

One asyncio loop runs everything that waits: the glove source (serial, BLE,
replay, or an emulated glove on a pty), the mocap source (its blocking SDK on a
worker thread), and the UDP socket. Nothing blocks the loop: each verified
glove frame is turned into one datagram with the newest mocap sample and sent
to every live subscriber right away (``FrameBuilder``); CONTROL datagrams are
answered by the sans-IO ``SubscriberTable``.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import logging
import os
import secrets
import signal
import sys
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from hrc import __version__
from hrc.dashboard.human_feed import HumanFeed
from hrc.errors import ConfigError, TransportError
from hrc.fingers import FINGERS
from hrc.glove.config import SerialLinkConfig
from hrc.glove.message import GloveFrame
from hrc.glove.source import GloveSource, open_glove_source
from hrc.human.config import HumanConfig, SimGloveConfig
from hrc.human.frame_builder import FrameBuilder
from hrc.human.latency import LatencyWindow
from hrc.human.rate import RateMeter
from hrc.human.sensor_record import SensorSample, encode_sensor_record
from hrc.human.sensors import SensorSet
from hrc.human.session_capture import SessionCapture
from hrc.human.subscriptions import SubscriberTable
from hrc.mocap.record import encode_mocap_record
from hrc.mocap.sample import MocapSample
from hrc.mocap.source import MocapSource
from hrc.ops.sdnotify import Notifier, keepalive
from hrc.security import load_security
from hrc.taps import TapContext, config_metadata, open_taps
from hrc.wire import Hello, Status

log = logging.getLogger("hrc.human")


@dataclass
class _Stats:
    glove: RateMeter = field(default_factory=RateMeter)
    mocap: RateMeter = field(default_factory=RateMeter)
    send_latency: LatencyWindow = field(default_factory=LatencyWindow)
    datagrams_sent: int = 0
    send_errors: int = 0


class _Udp(asyncio.DatagramProtocol):
    def __init__(self, daemon: HumanDaemon) -> None:
        self.daemon = daemon

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.daemon._on_control(data, addr, time.monotonic_ns())

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable from a vanished subscriber: its lease will lapse.
        self.daemon.stats.send_errors += 1


def _remove_handler(loop: asyncio.AbstractEventLoop, sig: signal.Signals) -> None:
    loop.remove_signal_handler(sig)


def _session_id_for(config: HumanConfig) -> int:
    """Random per start; a replayed capture always gets the same one (from its bytes)."""
    path = getattr(config.glove, "capture_path", None)
    if config.glove.kind == "replay" and path:
        with open(path, "rb") as f:
            return (zlib.crc32(f.read(1 << 16)) & 0xFFFFFFFF) | 1
    return secrets.randbits(32) | 1


class HumanDaemon:
    """``hrc-human run``. ``clock`` is the host's monotonic clock in ns."""

    def __init__(
        self,
        config: HumanConfig,
        *,
        capture_path: str | None = None,
        session_id: int | None = None,
        clock: Callable[[], int] = time.monotonic_ns,
        schedule: Any = None,
    ) -> None:
        # ``schedule``: the simulated person's GestureSchedule (sim glove/mocap);
        # None = a random hour drawn from the glove's seed.
        self._schedule = schedule
        self.config = config
        self.clock = clock
        self.session_id = session_id or _session_id_for(config)
        self.started_ns = clock()
        self.stats = _Stats()
        # [security]: the MAC key seals every FRAME and reply and must verify every request.
        self.security = load_security(config.security)
        self.builder = FrameBuilder(
            self.session_id,
            stale_ns=int(config.mocap_stale_ms * 1e6),
            trailer=self.security.trailer,
        )
        net = config.network
        self.table = SubscriberTable(
            session_id=self.session_id,
            allow=net.allow,
            lease_s=net.lease_s,
            max_subscribers=net.max_subscribers,
            hello=self._hello,
            status=self._status,
            trailer=self.security.trailer,
            replay=self.security.guard,
        )
        path = capture_path or config.capture.path
        self.capture = SessionCapture(path) if path else None
        self._transport: asyncio.DatagramTransport | None = None
        self._local: tuple[str, int] = (net.bind_host, net.bind_port)
        self._stopping = asyncio.Event()
        self._glove: GloveSource | None = None
        self._mocap: MocapSource | None = None
        self._emulator: Any = None
        self._latest_mocap: MocapSample | None = None
        self.ready = asyncio.Event()
        #: systemd (Type=notify): READY, STATUS, STOPPING, WATCHDOG from the event loop.
        self.notifier = Notifier.from_env()
        #: Set once any robot holds a lease (an as-fast-as-possible replay waits for it).
        self.subscribed = asyncio.Event()
        # Extra BLE sensors and the dashboard (docs/dashboard.md).
        self.sensors = SensorSet(config.sensors, self.on_sensor)
        dc = config.dashboard
        self.dashboard: HumanFeed | None = (
            HumanFeed(self, config.sensors, history_s=dc.history_s, display_hz=dc.display_hz)
            if dc.enabled
            else None
        )
        self.dashboard_url = ""
        self.dashboard_server: Any = None  # hrc.dashboard.server.DashboardServer, once serving
        # [taps] (docs/ecosystem.md): every FRAME also to MCAP / LSL / zenoh, off the loop.
        self.taps = open_taps(
            config.taps,
            TapContext(
                role="human",
                mocap_rate_hz=float(getattr(config.mocap, "rate_hz", 0.0)),
                metadata=config_metadata(config, session={"id": f"{self.session_id:08x}"}),
            ),
        )

    # -- CONTROL ---------------------------------------------------------------

    def _hello(self, lease_ms: int) -> Hello:
        mocap = self.config.mocap
        return Hello(
            software=f"hrc {__version__}",
            markers=FINGERS,
            glove_profile="thesis-nano-hc05",
            glove_rate_hz=self.stats.glove.rate_hz(self.clock()) or 87.0,
            mocap_source=mocap.kind,
            mocap_rate_hz=self.stats.mocap.rate_hz(self.clock()),
            lease_ms=lease_ms,
        )

    def status_counters(self) -> dict[str, int | float | str | bool]:
        now = self.clock()
        s = self.stats
        out: dict[str, int | float | str | bool] = {
            "session_id": self.session_id,
            "glove_rate_hz": round(s.glove.rate_hz(now), 2),
            "mocap_rate_hz": round(s.mocap.rate_hz(now), 2),
            "datagrams_sent": s.datagrams_sent,
            "send_errors": s.send_errors,
            "subscribers": len(self.table.targets(now)),
            "capture_failed": self.capture.failed if self.capture is not None else "",
        }
        out.update({f"security_{k}": v for k, v in self.security.status().items()})
        for name, meter in (("glove", s.glove), ("mocap", s.mocap)):
            age = meter.age_s(now)
            out[f"{name}_age_s"] = round(age, 4) if age is not None else -1.0
        out.update(
            {f"send_latency_{k}": round(v, 1) for k, v in s.send_latency.summary_us().items()}
        )
        out.update({f"frame_{k}": v for k, v in self.builder.counters.items()})
        if self._glove is not None:
            out.update({f"glove_{k}": v for k, v in self._glove.counters.items()})
        if self._mocap is not None:
            out.update({f"mocap_{k}": v for k, v in self._mocap.counters.items()})
        out.update({f"control_{k}": v for k, v in self.table.counters.items()})
        out.update({f"sensor_{k}": v for k, v in self.sensors.counters().items()})
        out.update(self.taps.counters())
        if self.dashboard_server is not None:
            out.update({f"dashboard_{k}": v for k, v in self.dashboard_server.counters().items()})
        return out

    def _status(self) -> Status:
        return Status(
            uptime_s=(self.clock() - self.started_ns) / 1e9, counters=self.status_counters()
        )

    def _on_control(self, data: bytes, addr: tuple[str, int], recv_ns: int) -> None:
        if self.capture is not None:
            self.capture.datagram(recv_ns, addr, self._local, data)
        for reply, peer in self.table.handle(data, addr, self.clock(), recv_ns):
            self._sendto(reply, peer)
        if not self.subscribed.is_set() and self.table.targets(self.clock()):
            self.subscribed.set()

    def _sendto(self, data: bytes, peer: tuple[str, int]) -> None:
        if self._transport is None:
            return
        try:
            self._transport.sendto(data, peer)
        except OSError:
            self.stats.send_errors += 1
            return
        self.stats.datagrams_sent += 1
        if self.capture is not None:
            self.capture.datagram(self.clock(), self._local, peer, data)

    # -- data path -------------------------------------------------------------

    def on_mocap(self, sample: MocapSample) -> None:
        """A new mocap sample (hrc.mocap.MocapSample): keep it as the newest."""
        self._latest_mocap = sample
        self.stats.mocap.tick(sample.t_ns)
        if self.capture is not None:
            self.capture.mocap(sample.t_ns, encode_mocap_record(sample))
        if self.dashboard is not None:
            self.dashboard.on_mocap(sample)

    def on_sensor(self, sensor_id: str, t_ns: int, values: tuple[float, ...]) -> None:
        """A sample of a ``[[sensors]]`` channel: to the capture (149) and the dashboard."""
        if self.capture is not None:
            self.capture.sensor(t_ns, encode_sensor_record(SensorSample(sensor_id, t_ns, values)))
        if self.dashboard is not None:
            self.dashboard.on_sensor(sensor_id, t_ns, values)

    def on_glove_frame(self, frame: GloveFrame) -> None:
        """A verified glove frame: one FRAME to every live subscriber, now."""
        t_glove = int(frame.time * 1e9) if frame.time is not None else self.clock()
        self.stats.glove.tick(t_glove)
        if self.dashboard is not None:
            self.dashboard.on_glove(frame, t_glove)
        now = self.clock()
        targets = self.table.targets(now)
        _, data = self.builder.build(frame, t_glove, self._latest_mocap, now)
        self.taps.frame(now, data)
        for peer in targets:
            self._sendto(data, peer)
        if targets:
            self.stats.send_latency.add(self.clock() - t_glove)

    async def _supervise(self) -> None:
        """Say what is wrong while it is wrong: a silent glove or mocap is logged
        (once per episode) and shows in status and in the FRAME flags."""
        interval = self.config.status.interval_s
        quiet = {"glove": False, "mocap": False}
        while True:
            await asyncio.sleep(interval)
            now = self.clock()
            self.security.tick(now / 1e9)  # insecure mode: the WARNING again every minute
            for name, meter, wanted in (
                ("glove", self.stats.glove, True),
                ("mocap", self.stats.mocap, self._mocap is not None),
            ):
                age = meter.age_s(now)
                silent = wanted and (age is None or age > max(1.0, interval))
                if silent and not quiet[name]:
                    src = self._glove if name == "glove" else self._mocap
                    why = getattr(src, "last_error", None) or "no data"
                    log.warning("%s source silent (%s); retrying in the background", name, why)
                elif quiet[name] and not silent:
                    log.warning("%s source streaming again", name)
                quiet[name] = silent
            log.info(
                "glove %.1f Hz, mocap %.1f Hz, %d subscribers, send p99 %s us",
                self.stats.glove.rate_hz(now),
                self.stats.mocap.rate_hz(now),
                len(self.table.targets(now)),
                self.stats.send_latency.summary_us().get("p99_us", "-"),
            )

    def status_line(self) -> str:
        """One line for ``systemctl status`` (STATUS=)."""
        now = self.clock()
        glove, mocap = self.stats.glove.rate_hz(now), self.stats.mocap.rate_hz(now)
        return ("INSECURE, " if self.security.insecure else "") + (
            f"glove {glove:.1f} Hz, mocap {mocap:.1f} Hz,"
            f" {len(self.table.targets(now))} subscribers,"
            f" {self.stats.datagrams_sent} datagrams sent"
        )

    def _log_security(self) -> None:
        st = self.security.status()
        if self.security.insecure:
            self.security.tick(self.clock() / 1e9)  # the first of the minutely WARNINGs
        else:
            log.info("datagrams authenticated: MAC key id %s", st["key_id"])

    def _on_glove_read(self, t_ns: int, data: bytes) -> None:
        if self.capture is not None:
            self.capture.glove_read(t_ns, data)

    # -- life cycle --------------------------------------------------------------

    def stop(self) -> None:
        self._stopping.set()

    async def run(self) -> None:
        """Until ``stop()`` or SIGINT/SIGTERM; raises ConfigError/TransportError at start-up."""
        loop = asyncio.get_running_loop()
        net = self.config.network
        try:
            transport, _ = await loop.create_datagram_endpoint(
                lambda: _Udp(self), local_addr=(net.bind_host, net.bind_port)
            )
        except OSError as exc:
            where = f"{net.bind_host}:{net.bind_port}"
            raise TransportError(
                f"cannot bind UDP {where} (network.bind_*): {exc.strerror or exc}"
            ) from exc
        self._transport = transport
        self._local = transport.get_extra_info("sockname")[:2]
        tasks: list[asyncio.Task[None]] = []
        supervisor: asyncio.Task[None] | None = None
        notify: asyncio.Task[None] | None = None
        dash: Any = None
        removers = self._install_signals(loop)
        try:
            await self._start_sources(tasks)
            supervisor = asyncio.create_task(self._supervise(), name="supervise")
            dash = await self._start_extras()
            self.ready.set()
            self.notifier.ready(self.status_line())
            # The watchdog is fed from this event loop: if it blocks, systemd restarts us.
            notify = asyncio.create_task(keepalive(self.notifier, self.status_line), name="sd")
            log.info(
                "hrc-human session %08x on %s:%d: glove %s, mocap %s",
                self.session_id,
                self._local[0],
                self._local[1],
                self.config.glove.kind,
                self.config.mocap.kind,
            )
            self._log_security()
            stop_wait = asyncio.ensure_future(self._stopping.wait())
            while not self._stopping.is_set():
                done, _ = await asyncio.wait(
                    [stop_wait, *tasks], return_when=asyncio.FIRST_COMPLETED
                )
                for t in done:
                    if t is not stop_wait and t.exception() is not None:
                        raise t.exception()  # type: ignore[misc]
                tasks = [t for t in tasks if not t.done()]
                if not tasks:
                    break  # a finite source (a replay) ended
        finally:
            self.notifier.stopping()
            for r in removers:
                r()
            if supervisor is not None:
                supervisor.cancel()
            if notify is not None:
                notify.cancel()
            await self.sensors.stop()
            if dash is not None:
                await dash.stop()
            await self._shutdown(tasks)

    async def _start_extras(self) -> Any:
        """Start the ``[[sensors]]`` and the dashboard server (None when it is off)."""
        self.sensors.start()
        if self.dashboard is None:
            return None
        from hrc.dashboard.server import DashboardServer  # noqa: PLC0415 (aiohttp: only if on)

        server = DashboardServer(self.dashboard, self.config.dashboard)
        self.dashboard_url = await server.start()
        self.dashboard_server = server
        log.info("hrc-human dashboard on %s", self.dashboard_url)
        return server

    async def _start_sources(self, tasks: list[asyncio.Task[None]]) -> None:
        cfg = self.config
        glove_path = getattr(cfg.glove, "capture_path", None)
        if cfg.glove.kind == "replay" and glove_path == getattr(cfg.mocap, "capture_path", ""):
            # One session capture for both: replay them together, in recorded order.
            from hrc.human.session_replay import SessionReplay  # noqa: PLC0415

            realtime = bool(getattr(cfg.glove, "realtime", False))
            replay = SessionReplay(
                glove_path,
                self.on_glove_frame,
                self.on_mocap,
                realtime=realtime,
                speed=getattr(cfg.glove, "speed", 1.0),
                start=None if realtime else self.subscribed,
            )
            self._glove = replay
            tasks.append(asyncio.create_task(replay.run(), name="replay"))
            return
        schedule = self._schedule
        if schedule is None and (cfg.mocap.kind == "sim" or isinstance(cfg.glove, SimGloveConfig)):
            from hrc.mocap.sim import GestureSchedule  # noqa: PLC0415

            seed = cfg.glove.seed if isinstance(cfg.glove, SimGloveConfig) else 0
            schedule = GestureSchedule.generate(seed, 3600.0)
        # Mocap first: the first glove frame should already find a sample.
        self._mocap = self._open_mocap(schedule)
        if self._mocap is not None:
            tasks.append(asyncio.create_task(self._mocap.run(), name="mocap"))
        glove_cfg = cfg.glove
        if isinstance(glove_cfg, SimGloveConfig):
            glove_cfg = await self._start_emulator(glove_cfg, schedule)
        elif (
            isinstance(glove_cfg, SerialLinkConfig)
            and sys.platform != "win32"  # COMx names are not paths
            and not os.path.exists(glove_cfg.port)
        ):
            raise ConfigError(
                f"glove.port: serial device {glove_cfg.port} does not exist "
                "(is the glove paired and bound? see docs/glove.md)"
            )
        if isinstance(glove_cfg, SerialLinkConfig):
            from hrc.glove.serial_link import SerialGloveLink  # noqa: PLC0415

            self._glove = SerialGloveLink(
                glove_cfg, self.on_glove_frame, on_read=self._on_glove_read
            )
        else:
            self._glove = open_glove_source(glove_cfg, self.on_glove_frame)
        tasks.append(asyncio.create_task(self._glove.run(), name="glove"))

    def _open_mocap(self, schedule: Any) -> MocapSource | None:
        cfg = self.config
        if cfg.mocap.kind == "sim":
            from hrc.mocap.sim import SimMocapSource  # noqa: PLC0415

            return SimMocapSource(
                cfg.mocap,
                schedule=schedule,
                table=cfg.table,
                occlusion=cfg.occlusion,
                on_sample=self.on_mocap,
            )
        from hrc.mocap.source import open_mocap_source  # noqa: PLC0415

        return open_mocap_source(
            cfg.mocap, table=cfg.table, occlusion=cfg.occlusion, on_sample=self.on_mocap
        )

    async def _start_emulator(self, cfg: SimGloveConfig, schedule: Any) -> SerialLinkConfig:
        from hrc.glove.emulator import GloveEmulator  # noqa: PLC0415
        from hrc.glove.link_model import LinkFaults  # noqa: PLC0415

        emu = GloveEmulator(
            schedule.glove_script(cfg.period_s),
            # The simulated hand repeats its schedule (SimHand loop): so does the glove.
            loop=True,
            keep_messages=1000,  # nobody scores a daemon's emulator: keep memory flat
            period_s=cfg.period_s,
            faults=LinkFaults(
                byte_loss=cfg.byte_loss, bit_flip=cfg.bit_flip, stall_rate_hz=cfg.stall_rate_hz
            ),
            seed=cfg.seed,
        )
        await emu.__aenter__()
        self._emulator = emu
        return SerialLinkConfig(port=emu.path)

    def _install_signals(self, loop: asyncio.AbstractEventLoop) -> list[Callable[[], None]]:
        removers: list[Callable[[], None]] = []
        if sys.platform == "win32":
            return removers  # Ctrl-C arrives as KeyboardInterrupt there
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                loop.add_signal_handler(sig, self.stop)
            except (RuntimeError, ValueError):
                continue  # not the main thread (tests run daemons in threads too)
            removers.append(functools.partial(_remove_handler, loop, sig))
        return removers

    async def _shutdown(self, tasks: list[asyncio.Task[None]]) -> None:
        if self._glove is not None:
            self._glove.stop()
        if self._mocap is not None:
            self._mocap.stop()
        for t in tasks:
            with contextlib.suppress(asyncio.TimeoutError, asyncio.CancelledError, Exception):
                await asyncio.wait_for(t, 2.0)
        for data, peer in self.table.stop_datagrams("human daemon stopping"):
            self._sendto(data, peer)
        if self._emulator is not None:
            with contextlib.suppress(Exception):
                await self._emulator.__aexit__(None, None, None)
        if self._transport is not None:
            self._transport.close()
            self._transport = None
        if self.capture is not None:
            self.capture.close()
        await asyncio.to_thread(self.taps.close)
