"""The human daemon end to end on loopback: an emulated glove on a real pty and
the simulated mocap hand -> hrc-human -> a UDP subscriber, with real sockets."""

from __future__ import annotations

import asyncio
import math
import socket
import struct
import time
from pathlib import Path
from typing import Any, TypeVar

import pytest
from conftest import async_wait_until, free_port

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
    Hello,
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
T = TypeVar("T")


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
        #: When each control arrived (monotonic ns, the daemon's clock), in order.
        self.control_ns: list[int] = []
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
            self.control_ns.append(time.monotonic_ns())
        self.got.set()

    def of(self, kind: type[T]) -> list[T]:
        """The control messages of one kind received so far, in order."""
        return [c.message for c in self.controls if isinstance(c.message, kind)]

    def hellos(self) -> list[Hello]:
        return self.of(Hello)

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


def seqs(sub: Subscriber) -> list[int]:
    return [f.seq for _, f, _ in sub.frames]


async def subscriber() -> Subscriber:
    loop = asyncio.get_running_loop()
    _, proto = await loop.create_datagram_endpoint(Subscriber, local_addr=("127.0.0.1", 0))
    return proto


async def stop(d: HumanDaemon, task: asyncio.Task[None]) -> None:
    d.stop()
    await asyncio.wait_for(task, TIMEOUT)


@pytest.mark.slow
def test_end_to_end_frames_carry_the_emulated_glove_and_hand(tmp_path: Path) -> None:
    port = free_port()
    # A long lease: on a slow machine the frames below may take a while to come.
    cfg = sim_config(tmp_path, port=port, lease_s=60.0)
    script = GestureSchedule.generate(3, 3600.0).glove_script(0.0115)

    async def scenario() -> Subscriber:
        d, task = await start(cfg)
        # Mocap is started first; wait for its first sample so every FRAME carries one.
        await async_wait_until(
            lambda: float(d.status_counters()["mocap_age_s"]) >= 0, what="a mocap sample"
        )
        sub = await subscriber()
        sub.send(Subscribe(lease_ms=60000, name="test"), ("127.0.0.1", port))
        await async_wait_until(lambda: len(sub.frames) >= 120, what="120 frames")
        sub.send(Subscribe(lease_ms=60000, name="test"), ("127.0.0.1", port))  # renew
        await async_wait_until(lambda: len(sub.hellos()) >= 2, what="the renewal's hello")
        await async_wait_until(lambda: len(sub.frames) >= 250, what="250 frames")
        await stop(d, task)
        await async_wait_until(lambda: sub.of(Stop), what="the CONTROL stop on shutdown")
        return sub

    sub = asyncio.run(asyncio.wait_for(scenario(), 120))
    frames = [f for _, f, _ in sub.frames]
    assert [h.lease_ms for h in sub.hellos()] == [60000, 60000]
    seqs = [f.seq for f in frames]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs))), "sequence not continuous on loopback"
    assert len({f.session_id for f in frames}) == 1
    # The glove sets the pace: one FRAME per glove message, none skipped or repeated,
    # and they are the emulator's messages in the order it wrote them.
    counters = [f.glove_counter for f in frames]
    assert counters == list(range(counters[0], counters[0] + len(counters))), counters[:20]
    assert all(f.glove_missed == 0 for f in frames)
    pressures = [f.pressures for f in frames]
    starts = [k for k, p in enumerate(script) if p == pressures[0]]
    assert any(
        all(script[(k + i) % len(script)] == p for i, p in enumerate(pressures)) for k in starts
    ), "the frames are not the emulator's messages, one for one and in order"
    # Every FRAME carries a mocap sample (one existed before the subscription).
    assert not any(f.flags & FrameFlags.MOCAP_NONE for f in frames)
    for f in frames:
        assert all(math.isfinite(v) for v in f.positions)
        assert all(s in tuple(MarkerState) for s in f.marker_states)
        assert f.t_mocap_ns > 0
        # Both samples are older than the FRAME that carries them: never from the future.
        assert f.t_send_ns >= f.t_mocap_ns
        assert f.t_send_ns >= f.t_glove_ns
    # Sent in the order the glove frames came (none held back to be sent later).
    assert [f.t_glove_ns for f in frames] == sorted(f.t_glove_ns for f in frames)
    assert [f.t_send_ns for f in frames] == sorted(f.t_send_ns for f in frames)
    # The positions are the simulated hand's: five fingertips a hand's size apart,
    # in the table frame (the sim table is rotated and raised: the frame undoes it).
    seen = [f for f in frames if all(s == MarkerState.SEEN for s in f.marker_states)]
    assert len(seen) > len(frames) // 2
    for f in seen:
        p = f.positions_mm()
        spread = max(float(((a - b) ** 2).sum()) ** 0.5 for a in p for b in p)
        assert 20.0 < spread < 300.0, spread
        assert abs(p[:, 2]).max() < 600.0  # above the table, not at the world's 740 mm
    # The hand moves: different mocap samples mostly carry different positions
    # (counted per sample, not per FRAME: how many samples fall between two glove
    # frames depends on the machine's timing).
    samples = {f.mocap_frame: tuple(f.positions) for f in seen}
    assert len(samples) > 10
    assert len(set(samples.values())) > len(samples) // 2


def test_lease_lapses_and_unsubscribe_stops_frames(tmp_path: Path) -> None:
    port = free_port()
    lease_s = 1.0
    cfg = sim_config(tmp_path, port=port, lease_s=lease_s)
    here = ("127.0.0.1", port)

    async def scenario() -> dict[str, Any]:
        d, task = await start(cfg)
        a = await subscriber()
        t_asked = time.monotonic_ns()
        a.send(Subscribe(lease_ms=60000, name="a"), here)  # capped at lease_s, never renewed
        await async_wait_until(lambda: a.frames, what="frames for a")
        # The lease lapses: the daemon drops a (its own count says when it did).
        await async_wait_until(lambda: d.table.counters.get("expired", 0) >= 1, what="a lapse")
        t_lapsed = time.monotonic_ns()
        # A sentinel: b subscribes after the lapse; had a still been a target, it would
        # have got b's frames too (each FRAME goes to every target at once).
        b = await subscriber()
        b.send(Subscribe(lease_ms=3000, name="b"), here)
        await async_wait_until(lambda: len(b.frames) >= 10, what="10 frames for b")
        b.send(Unsubscribe(), here)
        await async_wait_until(
            lambda: d.table.counters.get("unsubscribed", 0) >= 1, what="b's unsubscribe"
        )
        # The same sentinel for b's unsubscribe: c's frames are all after it.
        c = await subscriber()
        c.send(Subscribe(lease_ms=3000, name="c"), here)
        await async_wait_until(lambda: len(c.frames) >= 10, what="10 frames for c")
        await stop(d, task)
        return {
            "a": a, "b": b, "c": c, "t_asked": t_asked, "t_lapsed": t_lapsed,
            "expired": d.table.counters.get("expired", 0),
        }  # fmt: skip

    out = asyncio.run(asyncio.wait_for(scenario(), 60))
    a, b, c = out["a"], out["b"], out["c"]
    assert [h.lease_ms for h in a.hellos()] == [round(lease_s * 1000)]  # the cap is granted
    assert out["expired"] == 1  # only a lapsed: b left by unsubscribing, c by the stop
    # Not before the lease could lapse ...
    assert out["t_lapsed"] - out["t_asked"] >= lease_s * 1e9
    # ... and no FRAME to a was sent after its lease (it ends at the latest when its
    # hello arrived plus the grant), nor after the lapse (b's frames all came later).
    t_hello = a.control_ns[0]
    assert all(f.t_send_ns < t_hello + lease_s * 1e9 for _, f, _ in a.frames)
    assert max(seqs(a)) < min(seqs(b)), "frames kept coming after the lease lapsed"
    assert max(seqs(b)) < min(seqs(c)), "frames kept coming after unsubscribe"
    assert not b.of(Stop)  # unsubscribed: nothing to stop


def test_ping_and_status(tmp_path: Path) -> None:
    port = free_port()
    cfg = sim_config(tmp_path, port=port, lease_s=60.0)

    async def scenario() -> tuple[Pong, Any, int]:
        d, task = await start(cfg)
        sub = await subscriber()
        sub.send(Subscribe(lease_ms=60000, name="s"), ("127.0.0.1", port))
        await async_wait_until(lambda: len(sub.frames) >= 20, what="20 frames")
        sub.send(Ping(id=42, t1_ns=123), ("127.0.0.1", port))
        await async_wait_until(lambda: sub.of(Pong), what="the pong")
        # The rates are over the last second: ask until both sources show in them
        # (on a busy machine one answer may fall in a gap).
        for _ in range(100):
            # Counted before the request: each of these FRAMEs was sent, and so
            # counted, before the daemon made its answer.
            got = len(sub.frames)
            status = await query_status("127.0.0.1", port, timeout_s=5.0)
            if status.counters["glove_rate_hz"] > 0 and status.counters["mocap_rate_hz"] > 0:
                break
        await stop(d, task)
        return sub.of(Pong)[0], status, got

    pong, status, got = asyncio.run(asyncio.wait_for(scenario(), 120))
    assert pong.id == 42 and pong.t1_ns == 123 and pong.t3_ns >= pong.t2_ns > 0
    c = status.counters
    assert c["subscribers"] == 1
    assert c["glove_rate_hz"] > 0
    assert c["mocap_rate_hz"] > 0
    # Every FRAME the subscriber got had been counted when the status was made.
    assert c["frame_frames"] >= got >= 20
    assert c["datagrams_sent"] >= got + 2  # + the hello and the pong
    assert "send_latency_p99_us" in c


@pytest.mark.slow
def test_capture_then_replay_gives_identical_frames(tmp_path: Path) -> None:
    port = free_port()
    cap = tmp_path / "session.pcapng"
    cfg = sim_config(tmp_path, port=port)

    async def record() -> int:
        d, task = await start(cfg, capture_path=str(cap))
        sub = await subscriber()
        sub.send(Subscribe(lease_ms=3000, name="rec"), ("127.0.0.1", port))
        # Enough of a session: every FRAME is a glove read, and 60 distinct mocap
        # samples in them mean at least as many captured (the capture has them all).
        await async_wait_until(
            lambda: len(sub.frames) >= 120 and len({f.mocap_frame for _, f, _ in sub.frames}) > 60,
            what="120 frames carrying 60 mocap samples",
        )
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
        d, task = await start(p)
        sub = await subscriber()
        sub.send(Subscribe(lease_ms=10000, name="replay"), ("127.0.0.1", cfgd.network.bind_port))
        await asyncio.wait_for(task, TIMEOUT)  # the replay ends by itself
        # The stop is sent after the last FRAME, on the same socket: once it is here,
        # so is every FRAME before it.
        await async_wait_until(lambda: sub.of(Stop), what="the stop after the replay")
        assert len(sub.frames) == d.builder.counters["frames"]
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
