"""The dashboard in a real browser: headless Chromium, driven over the DevTools
protocol (CDP, through aiohttp's WebSocket client), against a robot daemon fed
by a replayed FRAME capture over real UDP (hrc.robot.frame_replay).

What is checked: the page loads with no console error or exception; the graphs
receive data and keep updating (rows counted by the page, pixels drawn); the
explanation panel changes when the wave trigger fires; the CSV export downloads
through the page's link and its rows match the replayed FRAMEs. A screenshot is
saved (tmp_path, and ``$HRC_TEST_ARTIFACTS`` when set; ``HRC_UPDATE_SCREENSHOT=1``
also rewrites docs/dashboard.png).
"""

from __future__ import annotations

import asyncio
import base64
import contextlib
import csv
import io
import json
import os
import shutil
import subprocess
import time
from pathlib import Path
from typing import Any

import aiohttp
import pytest
from conftest import WAIT_S, require_tool
from test_robot_capture_replay import frames_of, free_port, write_capture

from hrc.dashboard.config import DashboardConfig
from hrc.models import INTENT, RESPONSES, bundled
from hrc.robot.config import IntentConfig, ResponsesConfig, RobotConfig, RobotNetworkConfig
from hrc.robot.daemon import RobotDaemon
from hrc.robot.frame_replay import capture_frames, replay_frames
from hrc.wire import FrameDatagram, decode_datagram

ROOT = Path(__file__).resolve().parents[1]


class Cdp:
    """A minimal DevTools client: one browser WebSocket, flat sessions."""

    def __init__(self, ws: aiohttp.ClientWebSocketResponse) -> None:
        self.ws = ws
        self._id = 0
        self._pending: dict[int, asyncio.Future[Any]] = {}
        self.events: list[dict[str, Any]] = []
        self._reader = asyncio.create_task(self._read())

    async def _read(self) -> None:
        async for msg in self.ws:
            if msg.type != aiohttp.WSMsgType.TEXT:
                break
            m = json.loads(msg.data)
            if "id" in m and m["id"] in self._pending:
                fut = self._pending.pop(m["id"])
                if "error" in m:
                    fut.set_exception(RuntimeError(f"CDP error: {m['error']}"))
                else:
                    fut.set_result(m.get("result", {}))
            elif "method" in m:
                self.events.append(m)

    async def send(self, method: str, session: str | None = None, **params: Any) -> Any:
        self._id += 1
        fut: asyncio.Future[Any] = asyncio.get_running_loop().create_future()
        self._pending[self._id] = fut
        msg: dict[str, Any] = {"id": self._id, "method": method, "params": params}
        if session:
            msg["sessionId"] = session
        await self.ws.send_str(json.dumps(msg))
        return await asyncio.wait_for(fut, WAIT_S)

    async def evaluate(self, session: str, expr: str) -> Any:
        r = await self.send(
            "Runtime.evaluate", session, expression=expr, returnByValue=True, awaitPromise=True
        )
        if "exceptionDetails" in r:
            raise AssertionError(f"page script failed: {r['exceptionDetails']}")
        return r["result"].get("value")

    def errors(self) -> list[str]:
        out = []
        for e in self.events:
            m, p = e["method"], e.get("params", {})
            if m == "Runtime.exceptionThrown":
                out.append(json.dumps(p["exceptionDetails"])[:500])
            elif m == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
                out.append(json.dumps(p.get("args"))[:500])
            elif m == "Log.entryAdded" and p["entry"]["level"] == "error":
                out.append(p["entry"].get("text", "") + " " + p["entry"].get("url", ""))
        return out

    async def close(self) -> None:
        self._reader.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await self._reader
        await self.ws.close()


async def _until(pred: Any, what: str, timeout: float = WAIT_S) -> Any:
    """Poll the async ``pred`` until it returns something truthy; fail after the bound."""
    end = time.monotonic() + timeout
    while True:
        got = await pred()
        if got:
            return got
        if time.monotonic() > end:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        await asyncio.sleep(0.1)  # between polls (each one a CDP round trip)


def _launch(chromium: str, profile: Path) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        [
            chromium,
            "--headless=new",
            "--no-sandbox",  # tests run as root in CI containers
            "--disable-gpu",
            "--no-first-run",
            "--disable-extensions",
            "--remote-debugging-port=0",
            "--remote-debugging-address=127.0.0.1",
            f"--user-data-dir={profile}",
            "--window-size=1400,1100",
            "about:blank",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )


async def _browser_ws(profile: Path, proc: subprocess.Popen[bytes]) -> str:
    port_file = profile / "DevToolsActivePort"

    async def ready() -> bool:
        assert proc.poll() is None, f"chromium exited with {proc.returncode}"
        return port_file.is_file() and len(port_file.read_text().splitlines()) >= 2

    await _until(ready, "chromium's DevTools port")
    port, path = port_file.read_text().splitlines()[:2]
    return f"ws://127.0.0.1:{port}{path}"


def _frames(cap: Path) -> dict[int, FrameDatagram]:
    out = {}
    for _, payload in capture_frames(cap):
        f = decode_datagram(payload)
        assert isinstance(f, FrameDatagram)
        out[f.seq] = f
    return out


PAGE_STATE = """JSON.stringify({
  pushes: hrcDash.pushes, rows: hrcDash.rows, side: hrcDash.side,
  action: document.getElementById('explain-action').textContent,
  n: hrcDash.explanationN, decisions: hrcDash.decisions.length,
  ink: (() => { const c = document.getElementById('g-pressure');
    const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
    let k = 0; for (let i = 3; i < d.length; i += 4) if (d[i]) k++; return k; })(),
  conn: document.getElementById('conn').textContent })"""


async def _session(tmp_path: Path, chromium: str) -> dict[str, Any]:
    port = free_port()
    cap = tmp_path / "wave.pcapng"
    write_capture(cap, [frames_of("wave", 0)], port)
    cfg = RobotConfig(
        intent=IntentConfig(model=str(bundled(INTENT))),
        network=RobotNetworkConfig(human_port=port),
        responses=ResponsesConfig(**{g: str(bundled(f)) for g, f in RESPONSES.items()}),
        dashboard=DashboardConfig(enabled=True, bind="127.0.0.1:0", display_hz=10.0),
    )
    rd = RobotDaemon(cfg)
    daemon = asyncio.create_task(rd.run())
    profile, downloads = tmp_path / "profile", tmp_path / "downloads"
    downloads.mkdir()
    proc = _launch(chromium, profile)
    out: dict[str, Any] = {"cap": cap, "daemon": rd}
    try:
        ws_url = await _browser_ws(profile, proc)
        await asyncio.wait_for(rd.ready.wait(), 2 * WAIT_S)
        assert rd._transport is not None
        robot = rd._transport.get_extra_info("sockname")[:2]
        async with aiohttp.ClientSession() as http:
            cdp = Cdp(await http.ws_connect(ws_url, max_msg_size=0))
            try:
                await cdp.send(
                    "Browser.setDownloadBehavior",
                    behavior="allow",
                    downloadPath=str(downloads),
                    eventsEnabled=True,
                )
                target = (await cdp.send("Target.createTarget", url="about:blank"))["targetId"]
                sid = (await cdp.send("Target.attachToTarget", targetId=target, flatten=True))[
                    "sessionId"
                ]
                for domain in ("Runtime", "Log", "Page"):
                    await cdp.send(f"{domain}.enable", sid)
                await cdp.send("Page.navigate", sid, url=rd.dashboard_url)

                async def state() -> dict[str, Any]:
                    raw = await cdp.evaluate(sid, f"window.hrcDash ? {PAGE_STATE} : ''")
                    return json.loads(raw) if raw else {}

                first = await _until(
                    lambda: _ok(state(), lambda s: s.get("conn") == "live"), "the page"
                )
                out["before"] = first
                replay = asyncio.create_task(
                    replay_frames(cap, robot, bind=("127.0.0.1", port), speed=2.0)
                )
                mid = out["mid"] = await _until(
                    lambda: _ok(state(), lambda s: s["rows"].get("pressure", 0) > 100),
                    "pressure rows",
                )
                out["stats"] = await replay

                def updated(s: dict[str, Any]) -> bool:
                    # The panel shows the decision, and the graphs got more since "mid"
                    # (however far behind a busy machine left the page).
                    return (
                        s["decisions"] >= 1
                        and s["n"] >= 2
                        and s["pushes"] > mid["pushes"]
                        and s["rows"]["pressure"] > mid["rows"]["pressure"]
                    )

                after = out["after"] = await _until(
                    lambda: _ok(state(), updated), "the explanation panel and more rows"
                )
                # A few more pushes before the screenshot: the servo and link panels.
                await _until(
                    lambda: _ok(state(), lambda s: s["pushes"] >= after["pushes"] + 3),
                    "3 more pushes",
                )
                shot = await cdp.send("Page.captureScreenshot", sid, format="png")
                out["png"] = base64.b64decode(shot["data"])
                # The export, as a user does it: pick the stream and click the link.
                await cdp.evaluate(
                    sid,
                    "(() => { const s = document.getElementById('csv-stream');"
                    " s.value = 'pressure'; s.dispatchEvent(new Event('change'));"
                    " document.getElementById('csv-link').click(); return 1; })()",
                )

                async def downloaded() -> Path | None:
                    done = [
                        e
                        for e in cdp.events
                        if e["method"] == "Browser.downloadProgress"
                        and e["params"]["state"] == "completed"
                    ]
                    files = [p for p in downloads.glob("*.csv") if p.stat().st_size]
                    return files[0] if done and files else None

                out["csv"] = await _until(downloaded, "the CSV download")
                out["errors"] = cdp.errors()
            finally:
                await cdp.close()
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
        rd.stop()
        await asyncio.wait_for(daemon, WAIT_S)
    return out


async def _ok(aw: Any, pred: Any) -> Any:
    s = await aw
    return s if s and pred(s) else None


def test_dashboard_in_headless_chromium(tmp_path: Path) -> None:
    chromium = require_tool("chromium")
    t_start = time.time()
    out = asyncio.run(asyncio.wait_for(_session(tmp_path, chromium), 10 * WAIT_S))
    rd: RobotDaemon = out["daemon"]
    png: bytes = out["png"]
    (tmp_path / "dashboard.png").write_bytes(png)
    if os.environ.get("HRC_TEST_ARTIFACTS"):
        art = Path(os.environ["HRC_TEST_ARTIFACTS"])
        art.mkdir(parents=True, exist_ok=True)
        shutil.copy(tmp_path / "dashboard.png", art / "dashboard.png")
    if os.environ.get("HRC_UPDATE_SCREENSHOT") == "1":
        shutil.copy(tmp_path / "dashboard.png", ROOT / "docs" / "dashboard.png")
    assert png.startswith(b"\x89PNG") and len(png) > 10_000

    assert out["errors"] == []  # no console error, no uncaught exception, no failed load
    before, mid, after = out["before"], out["mid"], out["after"]
    assert before["side"] == "robot"
    # Graphs receive data and update: more pushes and rows each time, ink on the canvas.
    assert after["pushes"] > mid["pushes"] > before["pushes"] >= 0
    assert after["rows"]["pressure"] > mid["rows"]["pressure"] > 100
    assert after["rows"]["intent"] == after["rows"]["pressure"]
    assert mid["ink"] > 2000
    # The explanation panel changed when the trigger fired.
    assert before["action"] == "waiting for the first decision"
    assert "wave" in after["action"] and after["action"] != before["action"]
    assert [d.gesture for d in rd.state.decisions] == ["wave"]

    # The CSV from the page's link holds the replayed FRAMEs, row for row.
    frames = _frames(out["cap"])
    text = Path(out["csv"]).read_text(encoding="utf-8")
    rows = list(csv.DictReader(io.StringIO(text)))
    assert rows and list(rows[0]) == [
        "t_unix_s",
        "seq",
        "t_glove_s",
        "thumb",
        "index",
        "middle",
        "ring",
        "pinky",
    ]
    assert len(rows) == rd.receiver.counters["frames"] >= 0.95 * len(frames)
    t_prev = 0.0
    for r in rows:
        f = frames[int(r["seq"])]
        assert tuple(int(r[k]) for k in ("thumb", "index", "middle", "ring", "pinky")) == (
            f.pressures
        )
        assert float(r["t_glove_s"]) == pytest.approx(f.t_glove_ns / 1e9, abs=1e-4)
        t = float(r["t_unix_s"])
        # Unix time, stamped while this test ran (a second's slack for rounding).
        assert t >= t_prev and t_start - 1 <= t <= time.time() + 1
        t_prev = t
