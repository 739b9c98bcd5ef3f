"""The dashboard's web side (aiohttp, on the daemon's own asyncio loop).

``make_app(source)`` serves the static front end (shipped in the package, no
CDN), ``/ws`` (a WebSocket the server pushes to at the display rate),
``/api/meta``, ``/api/state``, ``/api/csv`` and ``/api/capture``. One pump task
polls the daemon's feed and builds each push once for every browser; a browser
that cannot keep up (a send slower than ``SEND_TIMEOUT_S``) is dropped, so no
client ever holds the loop. Formatting a CSV runs in a worker thread on a copy
of the rows.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import time
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any, Final, Protocol

from aiohttp import WSMsgType, web

from hrc.dashboard.config import DashboardConfig
from hrc.dashboard.hub import Hub, format_csv
from hrc.errors import TransportError

log = logging.getLogger("hrc.dashboard")

#: A browser whose push takes longer than this is disconnected.
SEND_TIMEOUT_S: Final[float] = 1.0
#: What a browser gets of each stream when it connects.
BACKLOG_S: Final[float] = 30.0
#: Longest CSV export (the streams keep at most ``history_s`` anyway).
MAX_CSV_MINUTES: Final[float] = 60.0
_STATIC: Final = {
    "index.html": "text/html",
    "app.js": "text/javascript",
    "style.css": "text/css",
}


class DashboardSource(Protocol):
    """What a daemon hands the dashboard (``hrc.dashboard.robot_feed`` / ``human_feed``)."""

    hub: Hub
    #: "robot" or "human": which panels the page shows.
    side: str

    def poll(self, now_s: float) -> None:
        """At the display rate: refresh ``hub.state`` and the slow streams."""

    def capture_path(self) -> str | None:
        """The session capture (flushed), or None when the daemon records none."""


_SOURCE_KEY: Final = web.AppKey("source", DashboardSource)


def finite(obj: Any) -> Any:
    """``obj`` with every non-finite float replaced by None (JSON has no NaN)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Mapping):
        return {str(k): finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [finite(v) for v in obj]
    return obj


def _dumps(obj: Any) -> str:
    return json.dumps(finite(obj), separators=(",", ":"), allow_nan=False)


class _Pump:
    """The one task that turns the hub into pushes, ``display_hz`` times a second."""

    def __init__(self, source: DashboardSource, config: DashboardConfig) -> None:
        self.source = source
        self.config = config
        self.clients: set[web.WebSocketResponse] = set()
        self.budget = max(1, math.ceil(config.points_hz / config.display_hz))
        self._cursors = source.hub.cursors()
        self._event_seq = source.hub.event_seq
        self._task: asyncio.Task[None] | None = None
        self.pushes = 0
        self.dropped_clients = 0
        self.poll_errors = 0

    def hello(self) -> str:
        hub = self.source.hub
        return _dumps(
            {
                "type": "hello",
                "side": self.source.side,
                "capture": self.source.capture_path() is not None,
                "display_hz": self.config.display_hz,
                **hub.meta(),
                "rows": hub.backlog(BACKLOG_S, math.ceil(self.config.points_hz * BACKLOG_S)),
                "events": [_event(e) for e in hub.events_since(0)],
                "state": hub.state,
            }
        )

    def tick(self) -> str | None:
        """Poll the feed; the push for this tick, or None when nobody listens."""
        hub = self.source.hub
        self.source.poll(time.time())
        if not self.clients:
            self._cursors = hub.cursors()
            self._event_seq = hub.event_seq
            return None
        rows, self._cursors = hub.delta(self._cursors, self.budget)
        events = hub.events_since(self._event_seq)
        self._event_seq = hub.event_seq
        return _dumps(
            {
                "type": "push",
                "t": time.time(),
                "rows": rows,
                "events": [_event(e) for e in events],
                "state": hub.state,
            }
        )

    async def run(self) -> None:
        period = 1.0 / self.config.display_hz
        next_t = time.monotonic()
        while True:
            next_t += period
            try:
                msg = self.tick()
            except Exception:  # a feed bug must not end the dashboard
                log.exception("dashboard poll failed")
                self.poll_errors += 1
                msg = None
            if msg is not None:
                await self._broadcast(msg)
                self.pushes += 1
            # Absolute schedule; after a stall, skip ahead rather than burst.
            next_t = max(next_t, time.monotonic())
            await asyncio.sleep(next_t - time.monotonic())

    async def _broadcast(self, msg: str) -> None:
        clients = list(self.clients)
        results = await asyncio.gather(
            *(asyncio.wait_for(ws.send_str(msg), SEND_TIMEOUT_S) for ws in clients),
            return_exceptions=True,
        )
        for ws, res in zip(clients, results, strict=True):
            if isinstance(res, BaseException):
                self.clients.discard(ws)
                self.dropped_clients += 1
                with contextlib.suppress(Exception):
                    await ws.close()

    def start(self) -> None:
        self._task = asyncio.create_task(self.run(), name="dashboard-pump")

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
        for ws in list(self.clients):
            with contextlib.suppress(Exception):
                await ws.close()
        self.clients.clear()


_PUMP_KEY: Final = web.AppKey("pump", _Pump)


def _event(e: Any) -> dict[str, Any]:
    return {"seq": e.seq, "t": e.t_s, "kind": e.kind, "data": e.data}


def _static_dir() -> Path:
    return Path(str(resources.files("hrc.dashboard") / "static"))


async def _index(request: web.Request) -> web.StreamResponse:
    return web.FileResponse(_static_dir() / "index.html", headers={"Cache-Control": "no-cache"})


async def _static(request: web.Request) -> web.StreamResponse:
    name = request.match_info["name"]
    if name not in _STATIC:  # a fixed list: no path from the URL reaches the disk
        raise web.HTTPNotFound(text=f"no static file {name!r}")
    return web.FileResponse(
        _static_dir() / name,
        headers={"Content-Type": _STATIC[name], "Cache-Control": "no-cache"},
    )


def _source(request: web.Request) -> DashboardSource:
    return request.app[_SOURCE_KEY]


def _pump(request: web.Request) -> _Pump:
    return request.app[_PUMP_KEY]


async def _meta(request: web.Request) -> web.StreamResponse:
    src = _source(request)
    return web.Response(
        text=_dumps({"side": src.side, **src.hub.meta()}), content_type="application/json"
    )


async def _state(request: web.Request) -> web.StreamResponse:
    p = _pump(request)
    body = {
        "state": p.source.hub.state,
        "counts": {n: s.count for n, s in p.source.hub.streams.items()},
        "clients": len(p.clients),
        "pushes": p.pushes,
        "dropped_clients": p.dropped_clients,
    }
    return web.Response(text=_dumps(body), content_type="application/json")


def _error(status: type[web.HTTPException], message: str) -> web.HTTPException:
    return status(text=_dumps({"error": message}), content_type="application/json")


async def _csv(request: web.Request) -> web.StreamResponse:
    src = _source(request)
    name = request.query.get("stream", "")
    if name not in src.hub.streams:
        known = ", ".join(sorted(src.hub.streams))
        raise _error(web.HTTPNotFound, f"no stream {name!r} (streams: {known})")
    try:
        minutes = float(request.query.get("minutes", "10"))
    except ValueError:
        raise _error(web.HTTPBadRequest, "minutes must be a number") from None
    if not (math.isfinite(minutes) and 0 < minutes <= MAX_CSV_MINUTES):
        raise _error(web.HTTPBadRequest, f"minutes must be in (0, {MAX_CSV_MINUTES:g}]")
    stream = src.hub.streams[name]
    rows = src.hub.window_rows(name, minutes * 60.0, now_s=time.time())
    text = await asyncio.to_thread(format_csv, stream.columns, rows)
    filename = f"hrc-{src.side}-{name}-{time.strftime('%Y%m%d-%H%M%S')}.csv"
    return web.Response(
        text=text,
        content_type="text/csv",
        headers={"Content-Disposition": f'attachment; filename="{filename}"'},
    )


async def _capture(request: web.Request) -> web.StreamResponse:
    src = _source(request)
    path = src.capture_path()
    if path is None or not Path(path).is_file():
        raise _error(web.HTTPNotFound, "this daemon records no session capture ([capture] path)")
    return web.FileResponse(
        path,
        headers={"Content-Disposition": f'attachment; filename="{Path(path).name}"'},
    )


async def _ws(request: web.Request) -> web.StreamResponse:
    pump = _pump(request)
    ws = web.WebSocketResponse(heartbeat=10.0, max_msg_size=4096)
    await ws.prepare(request)
    await ws.send_str(pump.hello())
    pump.clients.add(ws)
    try:
        async for msg in ws:  # the page sends nothing that matters; drain until it goes
            if msg.type == WSMsgType.ERROR:
                break
    finally:
        pump.clients.discard(ws)
    return ws


def make_app(source: DashboardSource, config: DashboardConfig | None = None) -> web.Application:
    """The dashboard application for ``source`` (start it with ``DashboardServer``)."""
    cfg = config or DashboardConfig(enabled=True)
    app = web.Application()
    pump = _Pump(source, cfg)
    app[_SOURCE_KEY] = source
    app[_PUMP_KEY] = pump

    async def on_startup(_app: web.Application) -> None:
        pump.start()

    async def on_cleanup(_app: web.Application) -> None:
        await pump.stop()

    app.on_startup.append(on_startup)
    app.on_shutdown.append(on_cleanup)
    app.router.add_get("/", _index)
    app.router.add_get("/static/{name}", _static)
    app.router.add_get("/api/meta", _meta)
    app.router.add_get("/api/state", _state)
    app.router.add_get("/api/csv", _csv)
    app.router.add_get("/api/capture", _capture)
    app.router.add_get("/ws", _ws)
    return app


class DashboardServer:
    """``make_app`` bound to ``config.bind`` on the running loop."""

    def __init__(self, source: DashboardSource, config: DashboardConfig) -> None:
        self.config = config
        self.app = make_app(source, config)
        self._runner: web.AppRunner | None = None
        self.address: tuple[str, int] | None = None

    def counters(self) -> dict[str, int]:
        """For the daemon's status: browsers connected, pushes sent, slow browsers
        dropped, feed polls that failed."""
        pump = self.app[_PUMP_KEY]
        return {
            "clients": len(pump.clients),
            "pushes": pump.pushes,
            "dropped_clients": pump.dropped_clients,
            "poll_errors": pump.poll_errors,
        }

    @property
    def url(self) -> str:
        if self.address is None:
            return ""
        host, port = self.address
        return f"http://[{host}]:{port}/" if ":" in host else f"http://{host}:{port}/"

    async def start(self) -> str:
        """Bind and serve; ``TransportError`` when the address cannot be bound."""
        host, port = self.config.address()
        runner = web.AppRunner(
            self.app, handle_signals=False, access_log=None, shutdown_timeout=1.0
        )
        await runner.setup()
        site = web.TCPSite(runner, host, port)
        try:
            await site.start()
        except OSError as exc:
            await runner.cleanup()
            raise TransportError(
                f"dashboard: cannot bind {self.config.bind}: {exc.strerror or exc}"
            ) from exc
        self._runner = runner
        bound = runner.addresses[0]
        self.address = (str(bound[0]), int(bound[1]))
        log.info("dashboard on %s", self.url)
        return self.url

    async def stop(self) -> None:
        if self._runner is not None:
            await self._runner.cleanup()
            self._runner = None
