"""The human daemon under systemd: READY once the sources are up, STATUS with rates,
WATCHDOG=1 from its event loop (a blocked loop stops it), STOPPING on shutdown."""

from __future__ import annotations

import asyncio
import socket
import threading
import time
from pathlib import Path

from conftest import free_port

from hrc.human.config import load_human_config
from hrc.human.daemon import HumanDaemon
from hrc.ops.sdnotify import Notifier

REPO = Path(__file__).resolve().parents[1]




class Collector(threading.Thread):
    """systemd's end: (time, fields) for every notification, read at once."""

    def __init__(self, path: str) -> None:
        super().__init__(daemon=True)
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(path)
        self.sock.settimeout(0.05)
        self.seen: list[tuple[float, dict[str, str]]] = []
        self.done = threading.Event()

    def run(self) -> None:
        while not self.done.is_set():
            try:
                data = self.sock.recv(4096)
            except TimeoutError:
                continue
            fields = dict(line.split("=", 1) for line in data.decode().splitlines())
            self.seen.append((time.monotonic(), fields))
        self.sock.close()


async def _run(cfg: Path, path: str) -> tuple[float, float]:
    hd = HumanDaemon(load_human_config(cfg))
    hd.notifier = Notifier(path, 0.3, status_every_s=0.2)  # fed every 0.1 s
    task = asyncio.create_task(hd.run())
    await asyncio.wait_for(hd.ready.wait(), 20)
    await asyncio.sleep(0.8)
    t0 = time.monotonic()
    time.sleep(0.6)  # the event loop is blocked: nothing may feed the watchdog
    t1 = time.monotonic()
    await asyncio.sleep(0.4)
    hd.stop()
    await asyncio.wait_for(task, 20)
    return t0, t1


def test_notifications_follow_the_event_loop(tmp_path: Path) -> None:
    cfg = tmp_path / "human.toml"
    cfg.write_text(
        (REPO / "daemons" / "human-sim.toml")
        .read_text(encoding="utf-8")
        .replace("bind_port = 47700", f"bind_port = {free_port()}"),
        encoding="utf-8",
    )
    col = Collector(str(tmp_path / "notify"))
    col.start()
    try:
        t0, t1 = asyncio.run(asyncio.wait_for(_run(cfg, str(tmp_path / "notify")), 60))
        time.sleep(0.1)
    finally:
        col.done.set()
        col.join(5)
    msgs = [m for _, m in col.seen]
    assert msgs[0]["READY"] == "1"
    # An unauthenticated test daemon says so first (docs/security.md).
    assert msgs[0]["STATUS"].removeprefix("INSECURE, ").startswith("glove ")
    assert msgs[-1]["STOPPING"] == "1"
    # Rates appear once the emulated glove streams.
    statuses = [m.get("STATUS", "").removeprefix("INSECURE, ") for m in msgs[1:-1]]
    assert any(s.startswith("glove ") and " 0.0 Hz, mocap" not in s for s in statuses)
    fed = [t for t, m in col.seen if "WATCHDOG" in m]
    assert sum(t < t0 for t in fed) >= 5
    # While the loop was blocked nothing was sent (a 10 ms slack for the reader).
    assert not [t for t in fed if t0 + 0.01 < t < t1]
    assert any(t > t1 for t in fed)
