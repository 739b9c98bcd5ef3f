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

PROBE = {"event": "probe"}


class Inbox:
    def __init__(self) -> None:
        self.got: list[tuple[str, bytes]] = []
        self.cond = threading.Condition()

    def __call__(self, key: str, payload: bytes) -> None:
        with self.cond:
            self.got.append((key, payload))
            self.cond.notify_all()

    def wait_for(self, done: Any, timeout_s: float = 20.0) -> list[tuple[str, bytes]]:
        """What arrived, once ``done(got)`` holds or the bounded timeout passes."""
        with self.cond:
            self.cond.wait_for(lambda: done(self.got), timeout=timeout_s)
            return list(self.got)

    def wait(self, n: int, timeout_s: float = 20.0) -> list[tuple[str, bytes]]:
        """The first ``n`` (or all, on timeout) messages that are not probes."""
        return real(self.wait_for(lambda g: len(real(g)) >= n, timeout_s))


def is_probe(payload: bytes) -> bool:
    try:
        return bool(json.loads(payload).get("event") == "probe")
    except (ValueError, AttributeError):
        return False


def real(got: list[tuple[str, bytes]]) -> list[tuple[str, bytes]]:
    return [(k, p) for k, p in got if not is_probe(p)]


def probed(got: list[tuple[str, bytes]]) -> bool:
    return any(is_probe(p) for _, p in got)


def wait_routed(publish_probe: Any, boxes: list[Inbox], timeout_s: float = 20.0) -> int:
    """Publish probes until every subscriber has one: its interest has reached the
    publisher, so nothing published after this is lost to a late join. How many
    probes it took."""
    end = time.monotonic() + timeout_s
    n = 0
    while time.monotonic() < end:
        publish_probe()
        n += 1
        if all(any(is_probe(p) for _, p in b.wait_for(probed, 0.05)) for b in boxes):
            return n
    raise AssertionError(f"zenoh subscribers not routed after {timeout_s} s")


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
        # lossless: this burst of 200 FRAMEs is faster than any glove; with drop
        # congestion zenoh may lose some of it (by design), and the count here is exact
        TapsConfig(zenoh_listen=(endpoint,), name="arm1", zenoh_lossless=True),
        TapContext(role="robot", classes=("stand", "wave", "grab")),
    )
    sessions, (frames_box, all_box), _subs = subscribers(endpoint, ["hrc/**", "hrc/**"])
    try:
        probes = wait_routed(lambda: taps.explanation(0, PROBE), [frames_box, all_box])
        sd = synth_demo("wave", 0, 7)
        datas = [encode_frame(a.frame) for a in sd.accepted[:200]]
        for k, data in enumerate(datas):
            taps.frame(k, data)
        taps.decision(5, DecisionEvent(2.0, "wave", "held", (0.1, 0.8, 0.1)))
        taps.explanation(6, {"event": "decision", "t_s": 2.0, "n": 1, "gesture": "wave"})
        got_frames = [kp for kp in frames_box.wait(len(datas) + 2) if kp[0].endswith("/frame")]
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
    assert c["tap_zenoh_written"] == probes + len(datas) + 2 and c["tap_zenoh_dropped"] == 0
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
        probes = wait_routed(lambda: taps.explanation(0, PROBE), [box])
        taps.frame(1, encode_frame(synth_demo("wave", 0, 7).accepted[0].frame))
        taps.decision(2, DecisionEvent(1.0, "grab", "held", (0.0, 0.0, 1.0)))
        # One publisher over one link keeps its order: once this last marker is in,
        # a FRAME published before it would be in too.
        taps.explanation(3, {"event": "end"})
        got = box.wait(2)
    finally:
        taps.close()
        for s in sessions:
            s.close()
    assert [k for k, _ in got] == ["hrc/r2/decision", "hrc/r2/explanation"]
    # With frames on, bytes that are not a FRAME are counted, never published.
    taps2 = open_taps(
        TapsConfig(zenoh_listen=(f"tcp/127.0.0.1:{free_port()}",)), TapContext(role="human")
    )
    t2 = taps2.taps[0]
    taps2.frame(1, b"\x00garbage")
    taps2.close()
    assert t2.counters["errors"] == 1 and got
    assert tap.counters["written"] == probes + 2 + 1


def test_a_bad_endpoint_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="zenoh endpoint"):
        session_config(connect=["localhost:7447"])
    with pytest.raises(TransportError, match="zenoh"):
        open_session(session_config(listen=["tcp/203.0.113.1:1"]))  # not this host's address


@pytest.mark.slow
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
        taps=TapsConfig(zenoh_listen=(endpoint,), name="arm9", zenoh_lossless=True),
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
            await asyncio.to_thread(
                wait_routed, lambda: rd.taps.explanation(0, PROBE), [box]
            )
            for d in [*datas, b"not a frame"]:
                tr.sendto(d, robot)
                await asyncio.sleep(0.002)  # pacing, as a glove would: not a wait
            await asyncio.to_thread(
                box.wait_for,
                lambda g: len([k for k, _ in g if k.endswith("/frame")]) >= len(datas),
            )
            tr.close()
        finally:
            rd.stop()
            await asyncio.wait_for(task, 30)

    sessions, (box,), _ = subscribers(endpoint, ["hrc/**"])
    try:
        asyncio.run(asyncio.wait_for(scenario(), 90))
    finally:
        for s in sessions:
            s.close()
    frames = [p for k, p in box.got if k.endswith("/frame")]
    assert frames == datas  # accepted FRAMEs only, unchanged
