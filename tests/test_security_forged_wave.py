"""A forged wave: a FRAME capture sealed with the WRONG key, replayed over real UDP
into a robot daemon holding the right key, moves nothing (every FRAME dropped as
drop_bad_trailer before the model); the same capture sealed with the right key
triggers the wave once, and the daemon's explanation datagrams carry its MAC."""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import Any

import pytest
from conftest import async_wait_until, free_port

from hrc.demos.synth import synth_demo
from hrc.errors import DecodeError
from hrc.models import INTENT, RESPONSES, bundled
from hrc.robot.config import (
    ExplainConfig,
    IntentConfig,
    ResponsesConfig,
    RobotConfig,
    RobotNetworkConfig,
)
from hrc.robot.daemon import RobotDaemon
from hrc.robot.frame_replay import capture_frames, replay_frames
from hrc.security import SecurityConfig, generate_key_file, key_file_trailer
from hrc.wire import ControlDatagram, Explanation, Trailer, decode_datagram, encode_frame
from tests.test_robot_capture_replay import SEED, write_capture


class _Listener(asyncio.DatagramProtocol):
    def __init__(self) -> None:
        self.got: list[bytes] = []

    def datagram_received(self, data: bytes, addr: tuple[Any, ...]) -> None:
        self.got.append(data)


def wave_capture(path: Path, port: int, trailer: Trailer) -> int:
    sd = synth_demo("wave", 0, SEED)
    rows = [(a.recv_ns, encode_frame(a.frame, trailer)) for a in sd.accepted]
    return write_capture(path, [rows], port)


async def _replay(
    capture: Path, port: int, key: Path, *, speed: float
) -> tuple[RobotDaemon, list[bytes]]:
    loop = asyncio.get_running_loop()
    listener = _Listener()
    lt, _ = await loop.create_datagram_endpoint(lambda: listener, local_addr=("127.0.0.1", 0))
    lport = lt.get_extra_info("sockname")[1]
    cfg = RobotConfig(
        intent=IntentConfig(model=str(bundled(INTENT))),
        network=RobotNetworkConfig(human_port=port),
        responses=ResponsesConfig(**{g: str(bundled(f)) for g, f in RESPONSES.items()}),
        explain=ExplainConfig(send_to=(f"127.0.0.1:{lport}",)),
        security=SecurityConfig(key_file=str(key)),
    )
    rd = RobotDaemon(cfg)
    task = asyncio.create_task(rd.run())
    try:
        await asyncio.wait_for(rd.ready.wait(), 60)
        assert rd._transport is not None
        robot = rd._transport.get_extra_info("sockname")[:2]
        stats = await replay_frames(capture, robot, bind=("127.0.0.1", port), speed=speed)
        assert stats.frames > 0 and stats.unverified == stats.frames  # replayer has no key
        await async_wait_until(  # the last datagrams may still wait in the socket
            lambda: rd.receiver.counters["datagrams"] >= stats.frames, what="every datagram read"
        )
        await async_wait_until(lambda: not rd.state.running, 60, "the response to finish")
        await async_wait_until(  # every explanation datagram the daemon sent has arrived
            lambda: len(listener.got) >= rd.explain_sender._seq, what="the explanations"
        )
    finally:
        rd.stop()
        await asyncio.wait_for(task, 30)
        lt.close()
    return rd, listener.got


@pytest.mark.slow
def test_a_wave_sealed_with_the_wrong_key_moves_nothing(tmp_path: Path) -> None:
    right, wrong = tmp_path / "right.key", tmp_path / "wrong.key"
    generate_key_file(right, 1)
    generate_key_file(wrong, 1)  # same id, other secret: a forger who guessed the id
    port = free_port()
    cap = tmp_path / "forged.pcapng"
    n = wave_capture(cap, port, key_file_trailer(str(wrong)))
    assert len(list(capture_frames(cap))) == n  # not skipped: replayed unverified
    rd, explanations = asyncio.run(
        asyncio.wait_for(_replay(cap, port, right, speed=4.0), 120)
    )
    c = rd.receiver.counters
    assert c["drop_bad_trailer"] == n, dict(c)
    assert c["frames"] == 0 and rd.state.steps == 0  # the model never saw one
    assert rd.state.decisions == [] and rd.state.responses == []
    assert rd.servo.results == []
    assert explanations == []


@pytest.mark.slow
def test_the_same_wave_with_the_right_key_triggers_once(tmp_path: Path) -> None:
    right = tmp_path / "right.key"
    generate_key_file(right, 1)
    trailer = key_file_trailer(str(right))
    port = free_port()
    cap = tmp_path / "wave.pcapng"
    n = wave_capture(cap, port, trailer)
    rd, explanations = asyncio.run(
        asyncio.wait_for(_replay(cap, port, right, speed=1.0), 120)
    )
    c = rd.receiver.counters
    assert c["frames"] == n and c["drop_bad_trailer"] == 0, dict(c)
    assert [d.gesture for d in rd.state.decisions] == ["wave"]
    assert len(rd.servo.results) == 1 and rd.servo.results[0].arm_error == 0
    # Explanations are sealed with the daemon's key: they verify with it, not as CRC-32.
    assert explanations
    events = []
    for data in explanations:
        d = decode_datagram(data, trailer)
        assert isinstance(d, ControlDatagram) and isinstance(d.message, Explanation)
        events.append(d.message.event)
        with pytest.raises(DecodeError, match="bad_trailer_kind"):
            decode_datagram(data)  # not CRC-32 any more
    assert "decision" in events
