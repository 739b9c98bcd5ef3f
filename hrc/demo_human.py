"""The human half of the end-to-end demo, on real code paths and no hardware.

``hrc-human run`` with an emulated glove on a real pty (mild link faults) and
the simulated hand playing the same gestures, on loopback; a robot-like
subscriber holds a lease, pings, receives the pushed FRAMEs and asks for the
daemon's status. It prints a sample of what arrives and fails if anything is
wrong: undecodable datagrams, gaps in the sequence, pressures the glove never
sent.
"""

from __future__ import annotations

import asyncio
import itertools
import socket
import time
from typing import Any

from hrc.fingers import FINGERS
from hrc.human.config import HumanConfig, NetworkConfig, SimGloveConfig
from hrc.human.daemon import HumanDaemon
from hrc.mocap.config import OcclusionConfig, SimMocapConfig
from hrc.mocap.sim import GestureSchedule
from hrc.wire import (
    ControlDatagram,
    DecodeError,
    FrameDatagram,
    FrameFlags,
    Ping,
    Pong,
    Subscribe,
    decode_datagram,
    encode_control,
)


class _Robot(asyncio.DatagramProtocol):
    def __init__(self) -> None:
        self.frames: list[FrameDatagram] = []
        self.controls: list[ControlDatagram] = []
        self.rtt_us: list[float] = []
        self.errors = 0
        self.transport: Any = None
        self.seq = 0

    def connection_made(self, transport: Any) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        try:
            d = decode_datagram(data)
        except DecodeError:
            self.errors += 1
            return
        if isinstance(d, FrameDatagram):
            self.frames.append(d)
            return
        self.controls.append(d)
        if isinstance(d.message, Pong):  # NTP-style: (t4 - t1) - (t3 - t2)
            m = d.message
            self.rtt_us.append((time.monotonic_ns() - m.t1_ns - (m.t3_ns - m.t2_ns)) / 1e3)

    def send(self, msg: Any, to: tuple[str, int]) -> None:
        self.seq += 1
        self.transport.sendto(encode_control(ControlDatagram(0x0DE30DE3, self.seq, msg)), to)


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def _line(f: FrameDatagram) -> str:
    pos = f.positions_mm()
    tips = " ".join(
        f"{n[0]}({p[0]:6.1f},{p[1]:6.1f},{p[2]:5.1f})" for n, p in zip(FINGERS, pos, strict=True)
    )
    flags = "" if not f.flags else f" [{f.flags!r}]"
    dt_ms = (f.t_mocap_ns - f.t_glove_ns) / 1e6 if f.t_mocap_ns else float("nan")
    return f"seq {f.seq:5d} pressure {list(f.pressures)!s:22} mocap {dt_ms:+5.1f} ms  {tips}{flags}"


async def run_demo(seconds: float = 5.0, every: int = 40, seed: int = 1) -> int:
    port = _free_port()
    config = HumanConfig(
        network=NetworkConfig(bind_host="127.0.0.1", bind_port=port, allow=("127.0.0.1/32",)),
        glove=SimGloveConfig(seed=seed, byte_loss=1e-3, bit_flip=1e-3),
        mocap=SimMocapConfig(seed=seed),
        occlusion=OcclusionConfig(),
    )
    daemon = HumanDaemon(config)
    task = asyncio.create_task(daemon.run())
    await asyncio.wait_for(daemon.ready.wait(), 20)
    loop = asyncio.get_running_loop()
    _, robot = await loop.create_datagram_endpoint(_Robot, local_addr=("127.0.0.1", 0))
    addr = ("127.0.0.1", port)
    print(
        f"hrc-human session {daemon.session_id:08x} on 127.0.0.1:{port}: emulated glove + sim hand"
    )
    t_end = time.monotonic() + seconds
    printed = 0
    while time.monotonic() < t_end:
        robot.send(Subscribe(lease_ms=3000, name="demo-robot"), addr)
        robot.send(Ping(id=robot.seq, t1_ns=time.monotonic_ns()), addr)
        for _ in range(10):
            await asyncio.sleep(0.1)
            while printed < len(robot.frames):
                if printed % every == 0:
                    print(_line(robot.frames[printed]), flush=True)
                printed += 1
    status = daemon.status_counters()
    daemon.stop()
    await asyncio.wait_for(task, 20)
    robot.transport.close()
    frames = robot.frames
    script = set(GestureSchedule.generate(seed, 3600.0).glove_script(0.0115))
    seqs = [f.seq for f in frames]
    gaps = sum(1 for a, b in itertools.pairwise(seqs) if b != a + 1)
    wrong = sum(1 for f in frames if f.pressures not in script)
    mocap = sum(1 for f in frames if not f.flags & FrameFlags.MOCAP_NONE)
    rtts = sorted(robot.rtt_us)
    print(
        f"\n{len(frames)} FRAMEs in {seconds:.1f} s ({len(frames) / seconds:.1f} Hz), "
        f"{mocap} with mocap, {gaps} sequence gaps, {robot.errors} undecodable, "
        f"{wrong} with pressures the glove never sent; {len(rtts)} pongs"
        + (f" (round trip p50 {rtts[len(rtts) // 2]:.0f} us)" if rtts else "")
    )
    keys = ("glove_rate_hz", "mocap_rate_hz", "send_latency_p50_us", "send_latency_p99_us")
    print("daemon status: " + ", ".join(f"{k} {status[k]}" for k in keys if k in status))
    ok = frames and gaps == 0 and wrong == 0 and robot.errors == 0 and mocap > 0.9 * len(frames)
    print("demo: OK" if ok else "demo: FAILED", flush=True)
    return 0 if ok else 1
