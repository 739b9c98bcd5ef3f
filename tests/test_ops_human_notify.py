"""The human daemon under systemd: READY once the sources are up, STATUS with rates,
WATCHDOG=1 from its event loop (a blocked loop stops it), STOPPING on shutdown."""

from __future__ import annotations

import asyncio
import socket
import time
from pathlib import Path

from conftest import async_wait_until, free_port

from hrc.human.config import load_human_config
from hrc.human.daemon import HumanDaemon
from hrc.ops.sdnotify import Notifier

REPO = Path(__file__).resolve().parents[1]


class Collector:
    """systemd's end, read on the test's event loop: every notification, in order."""

    def __init__(self, path: str) -> None:
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(path)
        self.sock.setblocking(False)
        self.seen: list[dict[str, str]] = []

    def drain(self) -> list[dict[str, str]]:
        """Read everything queued now (a datagram is queued when ``sendto`` returns)."""
        got = []
        while True:
            try:
                data = self.sock.recv(4096)
            except BlockingIOError:
                break
            got.append(dict(line.split("=", 1) for line in data.decode().splitlines()))
        self.seen.extend(got)
        return got

    def watchdogs(self) -> int:
        return sum("WATCHDOG" in m for m in self.seen)


def _rates_shown(col: Collector) -> bool:
    statuses = [m.get("STATUS", "").removeprefix("INSECURE, ") for m in col.seen[1:]]
    return any(s.startswith("glove ") and " 0.0 Hz, mocap" not in s for s in statuses)


async def _run(cfg: Path, col: Collector, path: str) -> dict[str, object]:
    hd = HumanDaemon(load_human_config(cfg))
    hd.notifier = Notifier(path, 0.3, status_every_s=0.2)  # fed every 0.1 s
    loop = asyncio.get_running_loop()
    loop.add_reader(col.sock.fileno(), col.drain)
    task = asyncio.create_task(hd.run())
    try:
        await asyncio.wait_for(hd.ready.wait(), 20)
        # Rates appear once the emulated glove streams; the watchdog is being fed.
        await async_wait_until(
            lambda: _rates_shown(col) and col.watchdogs() >= 5, what="rates and 5 WATCHDOG=1"
        )
        col.drain()  # everything sent so far (the loop cannot send more until it runs)
        fed_before = col.watchdogs()
        time.sleep(0.6)  # the scenario, not a wait: the loop is blocked, nothing may feed it
        sent_while_blocked = col.drain()  # only a sender off the loop could have sent these
        n = len(col.seen)
        # Once the loop runs again, it feeds the watchdog again.
        await async_wait_until(
            lambda: any("WATCHDOG" in m for m in col.seen[n:]), what="WATCHDOG=1 after the block"
        )
        hd.stop()
        await asyncio.wait_for(task, 20)
    finally:
        loop.remove_reader(col.sock.fileno())
    col.drain()  # STOPPING=1 was sent before run() returned
    return {"fed_before": fed_before, "blocked": sent_while_blocked}


def test_notifications_follow_the_event_loop(tmp_path: Path) -> None:
    cfg = tmp_path / "human.toml"
    cfg.write_text(
        (REPO / "daemons" / "human-sim.toml")
        .read_text(encoding="utf-8")
        .replace("bind_port = 47700", f"bind_port = {free_port()}"),
        encoding="utf-8",
    )
    path = str(tmp_path / "notify")
    col = Collector(path)
    try:
        out = asyncio.run(asyncio.wait_for(_run(cfg, col, path), 60))
    finally:
        col.sock.close()
    msgs = col.seen
    assert msgs[0]["READY"] == "1"
    # An unauthenticated test daemon says so first (docs/security.md).
    assert msgs[0]["STATUS"].removeprefix("INSECURE, ").startswith("glove ")
    assert msgs[-1]["STOPPING"] == "1"
    assert out["fed_before"] >= 5
    # While the loop was blocked nothing was sent: the watchdog is fed from the loop.
    assert out["blocked"] == []
