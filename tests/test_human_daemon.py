"""The human daemon end to end on loopback: an emulated glove on a real pty and
the simulated mocap hand -> hrc-human -> a UDP subscriber, with real sockets."""

from __future__ import annotations

import asyncio
import math
import socket
import struct
from pathlib import Path
from typing import Any

import pytest
from conftest import free_port

from hrc.capture import LINKTYPE_RAW, LINKTYPE_USER0, LINKTYPE_USER1, open_capture
from hrc.capture.ipv4 import parse_udp
from hrc.human.config import load_human_config
from hrc.human.daemon import HumanDaemon
from hrc.human.status_client import query_status
from hrc.mocap.sim import GestureSchedule
from hrc.wire import (
    ControlDatagram,
    FrameDatagram,
    FrameFlags,
    MarkerState,
    Ping,
    Pong,
    Stop,
    Subscribe,
    Unsubscribe,
    decode_datagram,
    encode_control,
)

TIMEOUT = 20.0




def sim_config(
    tmp: Path, *, port: int, lease_s: float = 3.0, seed: int = 3, extra: str = ""
) -> Path:
    p = tmp / "human.toml"
    p.write_text(
        f"""
[network]
bind_host = "127.0.0.1"
bind_port = {port}
allow = ["127.0.0.1/32"]
lease_s = {lease_s}

[glove]
kind = "sim"
seed = {seed}

[mocap]
kind = "sim"
seed = {seed}
{extra}
"""
    )
    return p


class Subscriber(asyncio.DatagramProtocol):
    def __init__(self) -> None:
        self.frames: list[tuple[int, FrameDatagram, bytes]] = []
        self.controls: list[ControlDatagram] = []
        self.transport: Any = None
        self.seq = 0
        self.got = asyncio.Event()

    def connection_made(self, transport: Any) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        d = decode_datagram(data)
        if isinstance(d, FrameDatagram):
            self.frames.append((asyncio.get_running_loop().time().__int__(), d, data))
        else:
            self.controls.append(d)
        self.got.set()

    def send(self, msg: Any, to: tuple[str, int]) -> None:
        self.seq += 1
        self.transport.sendto(encode_control(ControlDatagram(0x5EB5, self.seq, msg)), to)


async def start(config: Path, **kw: Any) -> tuple[HumanDaemon, asyncio.Task[None]]:
    d = HumanDaemon(load_human_config(config), **kw)
    task = asyncio.create_task(d.run())
    ready = asyncio.ensure_future(d.ready.wait())
    done, _ = await asyncio.wait(
        [ready, task], timeout=TIMEOUT, return_when=asyncio.FIRST_COMPLETED
    )
    if task in done:
        task.result()  # raises the start-up error
    assert ready in done, "daemon did not become ready"
    return d, task


async def subscriber() -> Subscriber:
    loop = asyncio.get_running_loop()
    _, proto = await loop.create_datagram_endpoint(Subscriber, local_addr=("127.0.0.1", 0))
    return proto


async def stop(d: HumanDaemon, task: asyncio.Task[None]) -> None:
    d.stop()
    await asyncio.wait_for(task, TIMEOUT)


def test_end_to_end_frames_carry_the_emulated_glove_and_hand(tmp_path: Path) -> None:
    port = free_port()
    cfg = sim_config(tmp_path, port=port)
    script = set(GestureSchedule.generate(3, 3600.0).glove_script(0.0115))

    async def scenario() -> tuple[Subscriber, float]:
        d, task = await start(cfg)
        sub = await subscriber()
        sub.send(Subscribe(lease_ms=3000, name="test"), ("127.0.0.1", port))
        await asyncio.sleep(2.0)
        sub.send(Subscribe(lease_ms=3000, name="test"), ("127.0.0.1", port))  # renew
        t0 = len(sub.frames)
        await asyncio.sleep(1.0)
        rate = len(sub.frames) - t0
        await stop(d, task)
        await asyncio.sleep(0.1)
        return sub, rate

    sub, rate = asyncio.run(asyncio.wait_for(scenario(), 60))
    frames = [f for _, f, _ in sub.frames]
    assert 50 <= rate <= 120, rate  # the glove sets the pace (~87 Hz)
    seqs = [f.seq for f in frames]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs))), "sequence not continuous on loopback"
    assert len({f.session_id for f in frames}) == 1
    assert all(f.pressures in script for f in frames), "pressures must be the emulator's"
    with_mocap = [f for f in frames if not f.flags & FrameFlags.MOCAP_NONE]
    assert len(with_mocap) >= 0.9 * len(frames)
    for f in with_mocap:
        assert all(math.isfinite(v) for v in f.positions)
        assert all(s in tuple(MarkerState) for s in f.marker_states)
        assert f.t_mocap_ns > 0
        # The mocap sample is the newest at send time: never from the future, rarely old.
        assert f.t_send_ns >= f.t_mocap_ns
    # The positions are the simulated hand's: five fingertips a hand's size apart,
    # in the table frame (the sim table is rotated and raised: the frame undoes it).
    seen = [f for f in with_mocap if all(s == MarkerState.SEEN for s in f.marker_states)]
    assert len(seen) > len(with_mocap) // 2
    for f in seen:
        p = f.positions_mm()
        spread = max(float(((a - b) ** 2).sum()) ** 0.5 for a in p for b in p)
        assert 20.0 < spread < 300.0, spread
        assert abs(p[:, 2]).max() < 600.0  # above the table, not at the world's 740 mm
    assert len({tuple(f.positions) for f in seen}) > len(seen) // 2  # the hand moves
    ages = sorted(f.t_send_ns - f.t_glove_ns for f in frames)
    assert ages[len(ages) // 2] < 5_000_000  # median glove read -> send well under 5 ms
    assert any(isinstance(c.message, Stop) for c in sub.controls), "no CONTROL stop on shutdown"


def test_lease_lapses_and_unsubscribe_stops_frames(tmp_path: Path) -> None:
    port = free_port()
    cfg = sim_config(tmp_path, port=port, lease_s=0.5)

    async def scenario() -> tuple[int, int, int]:
        d, task = await start(cfg)
        a = await subscriber()
        a.send(Subscribe(lease_ms=60000, name="a"), ("127.0.0.1", port))
        await asyncio.sleep(0.4)
        during = len(a.frames)
        await asyncio.sleep(0.6)  # no renewal: the 0.5 s cap lapses
        before = len(a.frames)
        await asyncio.sleep(0.5)
        after = len(a.frames)
        b = await subscriber()
        b.send(Subscribe(lease_ms=3000, name="b"), ("127.0.0.1", port))
        await asyncio.sleep(0.3)
        b.send(Unsubscribe(), ("127.0.0.1", port))
        await asyncio.sleep(0.1)
        n_b = len(b.frames)
        await asyncio.sleep(0.4)
        assert len(b.frames) == n_b
        await stop(d, task)
        return during, before, after

    during, before, after = asyncio.run(asyncio.wait_for(scenario(), 60))
    assert during > 10
    assert after == before, "frames kept coming after the lease lapsed"


def test_ping_and_status(tmp_path: Path) -> None:
    port = free_port()
    cfg = sim_config(tmp_path, port=port)

    async def scenario() -> tuple[Pong, Any]:
        d, task = await start(cfg)
        sub = await subscriber()
        sub.send(Subscribe(lease_ms=3000, name="s"), ("127.0.0.1", port))
        await asyncio.sleep(1.2)
        sub.send(Ping(id=42, t1_ns=123), ("127.0.0.1", port))
        await asyncio.sleep(0.2)
        status = await query_status("127.0.0.1", port, timeout_s=2.0)
        await stop(d, task)
        pongs = [c.message for c in sub.controls if isinstance(c.message, Pong)]
        return pongs[0], status

    pong, status = asyncio.run(asyncio.wait_for(scenario(), 60))
    assert pong.id == 42 and pong.t1_ns == 123 and pong.t3_ns >= pong.t2_ns > 0
    c = status.counters
    assert c["subscribers"] == 1
    assert c["glove_rate_hz"] > 40
    assert c["mocap_rate_hz"] > 40
    assert "send_latency_p99_us" in c


def test_capture_then_replay_gives_identical_frames(tmp_path: Path) -> None:
    port = free_port()
    cap = tmp_path / "session.pcapng"
    cfg = sim_config(tmp_path, port=port)

    async def record() -> int:
        d, task = await start(cfg, capture_path=str(cap))
        sub = await subscriber()
        sub.send(Subscribe(lease_ms=3000, name="rec"), ("127.0.0.1", port))
        await asyncio.sleep(1.5)
        await stop(d, task)
        return len(sub.frames)

    live = asyncio.run(asyncio.wait_for(record(), 60))
    assert live > 50
    kinds: dict[int, int] = {}
    for rec in open_capture(cap):
        kinds[rec.linktype] = kinds.get(rec.linktype, 0) + 1
        if rec.linktype == LINKTYPE_RAW:
            pkt = parse_udp(rec.data)
            decode_datagram(pkt.payload)  # every captured datagram decodes
    assert kinds[LINKTYPE_USER0] > 50 and kinds[LINKTYPE_USER1] > 50 and kinds[LINKTYPE_RAW] > 50

    def replay_config(n: int) -> Path:
        d = tmp_path / f"replay{n}"
        d.mkdir()
        p = d / "replay.toml"
        p.write_text(
            f"""
[network]
bind_host = "127.0.0.1"
bind_port = {free_port()}
allow = ["127.0.0.1/32"]

[glove]
kind = "replay"
capture_path = "{cap}"
realtime = false

[mocap]
kind = "replay"
capture_path = "{cap}"
realtime = false
"""
        )
        return p

    async def replay(n: int) -> list[bytes]:
        p = replay_config(n)
        cfgd = load_human_config(p)
        _d, task = await start(p)
        sub = await subscriber()
        sub.send(Subscribe(lease_ms=10000, name="replay"), ("127.0.0.1", cfgd.network.bind_port))
        await asyncio.wait_for(task, TIMEOUT)  # the replay ends by itself
        await asyncio.sleep(0.05)
        return [data for _, _, data in sub.frames]

    first = asyncio.run(asyncio.wait_for(replay(1), 60))
    second = asyncio.run(asyncio.wait_for(replay(2), 60))
    assert len(first) >= live * 0.9

    def masked(b: bytes) -> bytes:
        return b[:16] + b"\x00" * 8 + b[24:116]  # t_send and the trailer over it vary

    assert [masked(b) for b in first] == [masked(b) for b in second]
    assert struct.unpack_from("<I", first[0], 8) == struct.unpack_from("<I", second[0], 8)


def test_start_up_errors_are_clear(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(
        '[glove]\nkind = "serial"\nport = "/dev/does-not-exist-hrc"\n[mocap]\nkind = "none"\n'
        f"[network]\nbind_port = {free_port()}\n"  # never the default: 47700 may be taken
    )
    from hrc.errors import ConfigError, HrcError  # noqa: PLC0415

    async def run_it() -> None:
        await HumanDaemon(load_human_config(bad)).run()

    with pytest.raises(ConfigError, match="does-not-exist"):
        asyncio.run(run_it())
    busy = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    busy.bind(("127.0.0.1", 0))
    port = busy.getsockname()[1]
    try:
        with pytest.raises(HrcError, match="cannot bind"):
            asyncio.run(run_it_with(sim_config(tmp_path, port=port)))
    finally:
        busy.close()


async def run_it_with(cfg: Path) -> None:
    await HumanDaemon(load_human_config(cfg)).run()
