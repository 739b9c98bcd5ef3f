"""The human daemon with a serial glove that is unplugged for 1 s and plugged back:
FRAMEs stop (nothing invented meanwhile), resume within ~1 s of the replug, and
the first FRAME after it carries GLOVE_RESYNC. Real pty, real UDP, the daemon's
own serial transport."""

from __future__ import annotations

import asyncio
import time
from pathlib import Path
from typing import Any

from conftest import free_port

from hrc.glove.emulator import GloveEmulator
from hrc.glove.script import random_walk
from hrc.human.config import load_human_config
from hrc.human.daemon import HumanDaemon
from hrc.wire import ControlDatagram, FrameDatagram, FrameFlags, Subscribe, decode_datagram
from hrc.wire import encode_control as enc

TIMEOUT = 20.0
#: Loose bound on replug -> first FRAME (the link's backoff is capped at 1 s).
RESUME_BOUND_S = 2.5


class Robot(asyncio.DatagramProtocol):
    """A subscriber that timestamps each FRAME as it arrives."""

    def __init__(self) -> None:
        self.frames: list[tuple[float, FrameDatagram]] = []
        self.transport: Any = None

    def connection_made(self, transport: Any) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        d = decode_datagram(data)
        if isinstance(d, FrameDatagram):
            self.frames.append((time.monotonic(), d))


async def wait_until(cond: Any, timeout: float = 5.0) -> None:
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            raise AssertionError("condition not met in time")
        await asyncio.sleep(0.005)


def test_unplug_replug_frames_stop_and_resume_with_resync(tmp_path: Path) -> None:
    link = tmp_path / "hrc-glove"
    port = free_port()
    cfg = tmp_path / "human.toml"
    cfg.write_text(
        f'[network]\nbind_host = "127.0.0.1"\nbind_port = {port}\nallow = ["127.0.0.1/32"]\n'
        f'[glove]\nkind = "serial"\nport = "{link}"\n'
        '[mocap]\nkind = "sim"\nseed = 3\n[security]\ninsecure = true\n'
    )

    async def main() -> dict[str, float]:
        loop = asyncio.get_running_loop()
        async with GloveEmulator(random_walk(400, seed=5), loop=True, link_path=link) as emu:
            d = HumanDaemon(load_human_config(cfg))
            task = asyncio.create_task(d.run())
            robot = Robot()
            tr, _ = await loop.create_datagram_endpoint(
                lambda: robot, local_addr=("127.0.0.1", 0)
            )
            try:
                await asyncio.wait_for(d.ready.wait(), TIMEOUT)
                sub = ControlDatagram(0x77, 1, Subscribe(lease_ms=5000, name="t"))
                tr.sendto(enc(sub), ("127.0.0.1", port))
                await wait_until(lambda: len(robot.frames) >= 30)
                emu.unplug()
                t_unplug = time.monotonic()
                await asyncio.sleep(1.0)
                n_before = len(robot.frames)
                emu.replug()
                t_replug = time.monotonic()
                await wait_until(lambda: len(robot.frames) > n_before, timeout=RESUME_BOUND_S + 1)
                await wait_until(lambda: len(robot.frames) >= n_before + 20)
            finally:
                d.stop()
                await asyncio.wait_for(task, TIMEOUT)
                tr.close()
        # In flight at the unplug: FRAMEs of messages the glove sent just before it.
        grace = 0.1
        during = [f for t, f in robot.frames if t_unplug + grace < t < t_replug]
        assert during == [], f"{len(during)} FRAMEs while the glove was unplugged"
        t_first, first = next((t, f) for t, f in robot.frames if t > t_replug)
        assert first.flags & FrameFlags.GLOVE_RESYNC, first
        resumed = t_first - t_replug
        assert resumed < RESUME_BOUND_S, resumed
        return {"resume_s": resumed}

    out = asyncio.run(asyncio.wait_for(main(), 60))
    print(f"FRAMEs resumed {out['resume_s'] * 1e3:.0f} ms after the replug")
