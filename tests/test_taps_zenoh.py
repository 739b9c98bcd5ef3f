"""The zenoh bridge over loopback: a daemon's tap publishes, two subscribers (each
its own peer session, explicit tcp/127.0.0.1 endpoints, no multicast scouting)
receive every FRAME with its bytes unchanged and the decisions and explanations
as JSON; the robot daemon's own frame path feeds it."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path
from typing import Any

import pytest
from conftest import free_port

from hrc.demos.synth import synth_demo
from hrc.errors import TransportError
from hrc.taps import DecisionEvent, TapContext, open_taps
from hrc.taps.config import TapsConfig
from hrc.taps.zenoh import frame_key, open_session, session_config, subscribe
from hrc.wire import encode_frame


class Inbox:
    def __init__(self) -> None:
        self.got: list[tuple[str, bytes]] = []
        self.lock = threading.Lock()

    def __call__(self, key: str, payload: bytes) -> None:
        with self.lock:
            self.got.append((key, payload))

    def wait(self, n: int, timeout_s: float = 10.0) -> list[tuple[str, bytes]]:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            with self.lock:
                if len(self.got) >= n:
                    return list(self.got)
            time.sleep(0.02)
        with self.lock:
            return list(self.got)


def subscribers(endpoint: str, key_exprs: list[str]) -> tuple[list[Any], list[Inbox], list[Any]]:
    sessions, inboxes, subs = [], [], []
    for expr in key_exprs:
        s = open_session(session_config(connect=[endpoint]))
        box = Inbox()
        subs.append(subscribe(s, expr, box))
        sessions.append(s)
        inboxes.append(box)
    return sessions, inboxes, subs


def test_two_subscribers_get_frames_decisions_and_explanations() -> None:
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    taps = open_taps(
        TapsConfig(zenoh_listen=(endpoint,), name="arm1"),
        TapContext(role="robot", classes=("stand", "wave", "grab")),
    )
    sessions, (frames_box, all_box), _subs = subscribers(endpoint, ["hrc/*/frame", "hrc/**"])
    try:
        time.sleep(0.5)  # the peers connect and declare their interest
        sd = synth_demo("wave", 0, 7)
        datas = [encode_frame(a.frame) for a in sd.accepted[:200]]
        for k, data in enumerate(datas):
            taps.frame(k, data)
        taps.decision(5, DecisionEvent(2.0, "wave", "held", (0.1, 0.8, 0.1)))
        taps.explanation(6, {"event": "decision", "t_s": 2.0, "n": 1, "gesture": "wave"})
        got_frames = frames_box.wait(len(datas))
        got_all = all_box.wait(len(datas) + 2)
    finally:
        taps.close()
        for s in sessions:
            s.close()
    session = sd.accepted[0].frame.session_id
    assert [k for k, _ in got_frames] == [frame_key("hrc", session)] * len(datas)
    assert [p for _, p in got_frames] == datas  # the protocol's own bytes, unchanged
    keys = [k for k, _ in got_all]
    assert keys.count(frame_key("hrc", session)) == len(datas)
    decision = json.loads(next(p for k, p in got_all if k == "hrc/arm1/decision"))
    assert decision == {
        "t_ns": 5,
        "t_s": 2.0,
        "gesture": "wave",
        "reason": "held",
        "probs": {"stand": 0.1, "wave": 0.8, "grab": 0.1},
    }
    expl = json.loads(next(p for k, p in got_all if k == "hrc/arm1/explanation"))
    assert expl["event"] == "decision" and expl["gesture"] == "wave"
    c = taps.counters()
    assert c["tap_zenoh_written"] == len(datas) + 2 and c["tap_zenoh_dropped"] == 0
    assert frame_key("hrc", 0xAB) == "hrc/000000ab/frame"


def test_frames_can_stay_off_and_invalid_frames_are_counted() -> None:
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    taps = open_taps(
        TapsConfig(zenoh_listen=(endpoint,), zenoh_frames=False, name="r2"),
        TapContext(role="robot"),
    )
    tap = taps.taps[0]
    sessions, (box,), _ = subscribers(endpoint, ["hrc/**"])
    try:
        time.sleep(0.5)
        taps.frame(1, encode_frame(synth_demo("wave", 0, 7).accepted[0].frame))
        taps.decision(2, DecisionEvent(1.0, "grab", "held", (0.0, 0.0, 1.0)))
        got = box.wait(1)
        time.sleep(0.2)
    finally:
        taps.close()
        for s in sessions:
            s.close()
    assert [k for k, _ in box.got] == ["hrc/r2/decision"]
    # With frames on, bytes that are not a FRAME are counted, never published.
    taps2 = open_taps(
        TapsConfig(zenoh_listen=(f"tcp/127.0.0.1:{free_port()}",)), TapContext(role="human")
    )
    t2 = taps2.taps[0]
    taps2.frame(1, b"\x00garbage")
    taps2.close()
    assert t2.counters["errors"] == 1 and got
    assert tap.counters["written"] == 2


def test_a_bad_endpoint_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="zenoh endpoint"):
        session_config(connect=["localhost:7447"])
    with pytest.raises(TransportError, match="zenoh"):
        open_session(session_config(listen=["tcp/203.0.113.1:1"]))  # not this host's address


def test_the_robot_daemon_republishes_accepted_frames(tmp_path: Path) -> None:
    import asyncio  # noqa: PLC0415

    from hrc.models import INTENT, bundled  # noqa: PLC0415
    from hrc.robot.config import IntentConfig, RobotConfig, RobotNetworkConfig  # noqa: PLC0415
    from hrc.robot.daemon import RobotDaemon  # noqa: PLC0415

    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    human = free_port()
    cfg = RobotConfig(
        intent=IntentConfig(model=str(bundled(INTENT))),
        network=RobotNetworkConfig(human_port=human),
        taps=TapsConfig(zenoh_listen=(endpoint,), name="arm9"),
    )
    sd = synth_demo("wave", 0, 7)
    datas = [encode_frame(a.frame) for a in sd.accepted[:50]]

    async def scenario() -> None:
        rd = RobotDaemon(cfg)
        task = asyncio.create_task(rd.run())
        try:
            await asyncio.wait_for(rd.ready.wait(), 60)
            assert rd._transport is not None
            robot = rd._transport.get_extra_info("sockname")[:2]
            loop = asyncio.get_running_loop()
            tr, _ = await loop.create_datagram_endpoint(
                asyncio.DatagramProtocol, local_addr=("127.0.0.1", human)
            )
            await asyncio.sleep(0.5)
            for d in [*datas, b"not a frame"]:
                tr.sendto(d, robot)
                await asyncio.sleep(0.002)
            await asyncio.to_thread(box.wait, len(datas))
            tr.close()
        finally:
            rd.stop()
            await asyncio.wait_for(task, 30)

    sessions, (box,), _ = subscribers(endpoint, ["hrc/*/frame"])
    try:
        asyncio.run(asyncio.wait_for(scenario(), 90))
    finally:
        for s in sessions:
            s.close()
    assert [p for _, p in box.got] == datas  # accepted FRAMEs only, unchanged
