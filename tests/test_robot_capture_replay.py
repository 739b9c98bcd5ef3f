"""Replay of FRAME captures into the robot daemon (real UDP, real model, sim arm):
a wave segment triggers the wave response exactly once; a stand-only capture
triggers nothing. The captures are written as a human daemon session capture
would be (IPv4/UDP records), from synthetic demonstrations the model never saw."""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest
from conftest import async_wait_until, free_port

from hrc.capture import LINKTYPE_RAW, CaptureRecord, PcapngWriter
from hrc.capture.ipv4 import UdpPacket, build_udp
from hrc.demos.synth import synth_demo
from hrc.models import INTENT, RESPONSES, bundled
from hrc.robot.config import IntentConfig, ResponsesConfig, RobotConfig, RobotNetworkConfig
from hrc.robot.daemon import RobotDaemon
from hrc.robot.frame_replay import capture_frames, replay_frames
from hrc.wire import encode_frame

SEED = 7  # not a seed the bundled models were trained or evaluated on (0 and 1)


def write_capture(path: Path, pieces: list[list[tuple[int, bytes]]], port: int) -> int:
    """Pieces of (recv_ns, FRAME bytes), laid end to end 0.5 s apart."""
    n = 0
    t = 1_700_000_000_000_000_000
    with PcapngWriter(path, (LINKTYPE_RAW,)) as w:
        for piece in pieces:
            t0 = piece[0][0]
            for recv, data in piece:
                pkt = build_udp(UdpPacket("127.0.0.1", port, "127.0.0.1", 40000, data))
                w.write(CaptureRecord(t + recv - t0, LINKTYPE_RAW, pkt))
                n += 1
            t += piece[-1][0] - t0 + 500_000_000
    return n


def frames_of(gesture: str, index: int, *, stand_only: bool = False) -> list[tuple[int, bytes]]:
    sd = synth_demo(gesture, index, SEED)
    rows = list(zip(sd.accepted, sd.truth, strict=True))
    if stand_only:  # the stand before the gesture, ending well before its onset
        onset = next(i for i, (_, lab) in enumerate(rows) if lab != "stand")
        rows = rows[: max(0, onset - 90)]
    return [(a.recv_ns, encode_frame(a.frame)) for a, _ in rows]


async def _replay(
    capture: Path, port: int, responses: dict[str, str] | None = None
) -> RobotDaemon:
    paths = {g: str(bundled(f)) for g, f in RESPONSES.items()} | (responses or {})
    cfg = RobotConfig(
        intent=IntentConfig(model=str(bundled(INTENT))),
        network=RobotNetworkConfig(human_port=port),
        responses=ResponsesConfig(**paths),
    )
    rd = RobotDaemon(cfg)
    task = asyncio.create_task(rd.run())
    try:
        await asyncio.wait_for(rd.ready.wait(), 60)
        assert rd._transport is not None
        robot = rd._transport.get_extra_info("sockname")[:2]
        stats = await replay_frames(capture, robot, bind=("127.0.0.1", port))
        assert stats.frames > 0 and stats.received > 0  # it subscribed and pinged
        await async_wait_until(  # the last datagrams may still wait in the socket
            lambda: rd.receiver.counters["datagrams"] >= stats.frames, what="every datagram read"
        )
        # let a running response (or a whole plan) finish
        await async_wait_until(lambda: not rd.state.running, 90, "the response to finish")
    finally:
        rd.stop()
        await asyncio.wait_for(task, 30)
    return rd




@pytest.mark.slow
def test_a_wave_capture_triggers_the_wave_response_exactly_once(tmp_path: Path) -> None:
    port = free_port()
    cap = tmp_path / "wave.pcapng"
    n = write_capture(cap, [frames_of("wave", 0)], port)
    assert len(list(capture_frames(cap))) == n
    rd = asyncio.run(asyncio.wait_for(_replay(cap, port), 120))
    assert [d.gesture for d in rd.state.decisions] == ["wave"]
    assert [g for g, _ in rd.state.responses] == ["wave"]
    assert len(rd.servo.results) == 1 and rd.servo.results[0].arm_error == 0
    assert not rd.state.fault
    assert rd.receiver.counters["frames"] == n, dict(rd.receiver.counters)  # all, in order


@pytest.mark.slow
def test_a_stand_only_capture_triggers_nothing(tmp_path: Path) -> None:
    port = free_port()
    cap = tmp_path / "stand.pcapng"
    pieces = [frames_of(g, i, stand_only=True) for g, i in (("wave", 1), ("grab", 1), ("wave", 2))]
    write_capture(cap, pieces, port)
    rd = asyncio.run(asyncio.wait_for(_replay(cap, port), 120))
    assert rd.state.decisions == []
    assert rd.servo.results == []
    assert rd.receiver.counters["frames"] > 3 * 100


def test_capture_frames_ignores_what_is_not_a_human_frame(tmp_path: Path) -> None:
    cap = tmp_path / "mixed.pcapng"
    data = frames_of("wave", 0)[:3]
    with PcapngWriter(cap, (LINKTYPE_RAW,)) as w:
        for t, payload in data:
            human = build_udp(UdpPacket("127.0.0.1", 5, "127.0.0.1", 6, payload))
            other = build_udp(UdpPacket("127.0.0.1", 9, "127.0.0.1", 6, payload))
            w.write(CaptureRecord(t, LINKTYPE_RAW, human))
            w.write(CaptureRecord(t + 1, LINKTYPE_RAW, b"\x45garbage"))
            w.write(CaptureRecord(t + 2, LINKTYPE_RAW, other))
    assert [p for _, p in capture_frames(cap)] == [p for _, p in data]



@pytest.mark.slow
def test_a_grab_capture_runs_the_planned_handover_action_by_action(tmp_path: Path) -> None:
    port = free_port()
    cap = tmp_path / "grab.pcapng"
    write_capture(cap, [frames_of("grab", 0)], port)
    task = Path(__file__).resolve().parents[1] / "hrc" / "tasks" / "handover" / "task.json"
    rd = asyncio.run(
        asyncio.wait_for(_replay(cap, port, responses={"grab": str(task)}), 180)
    )
    assert [d.gesture for d in rd.state.decisions] == ["grab"]
    # One trajectory per planned action, each started when the previous ended;
    # the sim arm has no object, so a closed gripper reads as a missed grasp.
    sent = [g for g, _ in rd.state.responses]
    assert len(sent) == len(rd.servo.results) >= 4 and set(sent) == {"grab"}
    assert all(r.arm_error == 0 for r in rd.servo.results)
    assert not rd.state.running and rd._episode is None


@pytest.mark.slow
def test_a_wave_on_held_mocap_data_triggers_nothing(tmp_path: Path) -> None:
    """Mocap dropout beyond the fill horizon: the markers are LOST (positions held),
    the model still steps, but held data never starts a response."""
    import dataclasses  # noqa: PLC0415

    from hrc.wire import MarkerState, decode_frame  # noqa: PLC0415

    port = free_port()
    sd = synth_demo("wave", 0, SEED)
    onset = next(i for i, lab in enumerate(sd.truth) if lab != "stand")
    rows = []
    for i, a in enumerate(sd.accepted):
        f = a.frame
        if i >= onset - 20:  # the hand vanishes just before the wave, for good
            f = dataclasses.replace(f, marker_states=(MarkerState.LOST,) * 5)
        rows.append((a.recv_ns, encode_frame(f)))
    assert decode_frame(rows[-1][1]).marker_states[0] == MarkerState.LOST
    cap = tmp_path / "held.pcapng"
    write_capture(cap, [rows], port)
    rd = asyncio.run(asyncio.wait_for(_replay(cap, port), 120))
    assert rd.state.decisions == [] and rd.servo.results == []
    assert rd.policy.counters.untrusted >= len(rows) - onset
    assert rd.state.steps == len(rows)  # the model stepped on every frame
