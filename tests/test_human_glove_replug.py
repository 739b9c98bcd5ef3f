"""The human daemon with a serial glove that is unplugged for a while and plugged
back: FRAMEs stop (nothing invented meanwhile), resume at the link's first attempt
after the replug (its backoff is capped at 1 s), and the first FRAME after it
carries GLOVE_RESYNC. Real pty, real UDP, the daemon's own serial transport.
Checked on the FRAMEs' own send stamps and the link's counters, not on how fast
the machine is."""

from __future__ import annotations

import asyncio
import time
from pathlib import Path
from typing import Any

import pytest
from conftest import async_wait_until, free_port

from hrc.glove.emulator import GloveEmulator
from hrc.glove.script import random_walk
from hrc.human.config import load_human_config
from hrc.human.daemon import HumanDaemon
from hrc.wire import ControlDatagram, FrameDatagram, FrameFlags, Subscribe, decode_datagram
from hrc.wire import encode_control as enc

TIMEOUT = 20.0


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


@pytest.mark.slow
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
            tr, _ = await loop.create_datagram_endpoint(lambda: robot, local_addr=("127.0.0.1", 0))

            def glove(name: str) -> int:
                return int(d.status_counters()[f"glove_{name}"])

            try:
                await asyncio.wait_for(d.ready.wait(), TIMEOUT)
                sub = ControlDatagram(0x77, 1, Subscribe(lease_ms=60000, name="t"))
                tr.sendto(enc(sub), ("127.0.0.1", port))
                await async_wait_until(lambda: len(robot.frames) >= 30, what="30 frames")
                emu.unplug()
                # The link has read all the old glove sent, then lost it.
                await async_wait_until(lambda: glove("disconnects") == 1, what="the disconnect")
                t_lost = time.monotonic_ns()
                # Unplugged while the link retries (each attempt fails: no device).
                await async_wait_until(lambda: glove("open_failures") >= 4, what="4 failed opens")
                failures = glove("open_failures")
                emu.replug()
                t_replug = time.monotonic_ns()
                await async_wait_until(
                    lambda: any(f.t_send_ns > t_replug for _, f in robot.frames),
                    what="a FRAME after the replug",
                )
                await async_wait_until(
                    lambda: sum(f.t_send_ns > t_replug for _, f in robot.frames) >= 20,
                    what="20 FRAMEs after the replug",
                )
                counters = {k: glove(k) for k in ("opens", "open_failures", "disconnects")}
            finally:
                d.stop()
                await asyncio.wait_for(task, TIMEOUT)
                tr.close()
        frames = [f for _, f in robot.frames]
        # FRAMEs of what the glove sent before the unplug were all sent before the link
        # noticed; none at all while it was unplugged.
        during = [f for f in frames if t_lost < f.t_send_ns < t_replug]
        assert during == [], f"{len(during)} FRAMEs while the glove was unplugged"
        after = [f for f in frames if f.t_send_ns > t_replug]
        assert all(f.t_glove_ns > t_replug for f in after)  # read from the new glove
        first = after[0]
        assert first.flags & FrameFlags.GLOVE_RESYNC, first
        # Resumed at the first attempt after the replug: no failed open after it.
        assert counters == {"opens": 2, "open_failures": failures, "disconnects": 1}
        return {"resume_s": (first.t_send_ns - t_replug) / 1e9}

    out = asyncio.run(asyncio.wait_for(main(), 120))
    print(f"FRAMEs resumed {out['resume_s'] * 1e3:.0f} ms after the replug")
