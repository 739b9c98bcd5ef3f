"""Real daemons on loopback with the fault relay between them: a lossy, duplicating,
reordering, jittery link with garbage bursts; an outage; restarts of either daemon.

Counters must add up against what the relay did, a standing person must never
trigger a response, and the intent state must reset after an outage or a new
human session.
"""

from __future__ import annotations

import asyncio
import time
from typing import Any

import pytest

from hrc.faults import FaultSpec
from hrc.faults.system import LoopbackSystem, SystemConfig, wait_for
from hrc.robot.daemon import RobotDaemon

HOSTILE = FaultSpec(
    loss=0.2,
    duplicate=0.05,
    reorder=0.05,
    reorder_delay_s=0.02,
    delay_s=0.002,
    jitter_s=0.005,
    garbage=0.01,
    garbage_burst=5,
)


def count_resets(rd: RobotDaemon) -> list[int]:
    """Record every reset of the intent model's state (a spy around the real call)."""
    calls: list[int] = []
    real = rd.model.reset

    def spy() -> None:
        calls.append(time.monotonic_ns())
        real()

    rd.model.reset = spy  # type: ignore[method-assign]
    return calls


def frames(rd: RobotDaemon) -> int:
    return rd.receiver.counters["frames"]


async def _hostile_link() -> dict[str, Any]:
    async with LoopbackSystem(SystemConfig(down=HOSTILE, up=FaultSpec(loss=0.2), seed=11)) as s:
        rd, relay = s.robot, s.relay
        assert rd is not None and relay is not None
        resets = count_resets(rd)
        await wait_for(lambda: frames(rd) > 300, 60, "frames through the lossy link")
        before_outage = len(resets)
        t_out = time.monotonic_ns()
        # 1.5 s, fifteen times stale_ms: a loaded host still polls inside the outage.
        relay.blackout(1.5)
        await wait_for(lambda: rd.receiver.stale(time.monotonic_ns()), 10, "stale in the outage")
        n = frames(rd)
        await wait_for(lambda: frames(rd) > n + 50, 30, "frames after the outage")
        after_outage = [t for t in resets if t > t_out]
        await asyncio.sleep(1.0)  # a second more of standing on the hostile link: scenario
        # Quiesce: no more FRAMEs, let the relay drain, then compare the books.
        await s.stop_human()
        await wait_for(lambda: len(relay.down_model) == 0, 30, "relay drained")
        await wait_for(
            lambda: rd.receiver.counters["datagrams"] >= relay.counters["down"]["out"],
            30,
            "every relayed datagram read",
        )
        return {
            "rc": dict(rd.receiver.counters),
            "relay": relay.counters["down"],
            "decisions": len(rd.state.decisions),
            "fault": rd.state.fault,
            "before_outage": before_outage,
            "after_outage": after_outage,
            "subscribes": rd.subscription.counters["subscribes"],
        }


@pytest.mark.slow
def test_hostile_link_counts_add_up_no_false_trigger_and_outage_resets() -> None:
    r = asyncio.run(asyncio.wait_for(_hostile_link(), 120))
    rc, d = r["rc"], r["relay"]
    print("receiver", rc, "relay", d)
    # Everything the relay sent arrived (loopback) and was either used or dropped, by reason.
    assert rc["datagrams"] == d["out"]
    garbage_drops = sum(
        v
        for k, v in rc.items()
        if k.startswith("drop_") and k not in ("drop_duplicate", "drop_reordered", "drop_late")
    )
    assert garbage_drops == d.get("garbage", 0) > 0
    genuine = rc["frames"] + rc.get("drop_duplicate", 0) + rc.get("drop_reordered", 0)
    assert genuine + rc["control"] == d["passed"] + d.get("duplicated", 0)
    assert rc.get("drop_duplicate", 0) >= 1 and rc["lost"] >= 1
    lost_by_relay = d.get("dropped", 0) + d.get("dropped_burst", 0) + d["dropped_blackout"]
    assert rc["lost"] <= lost_by_relay + rc.get("drop_reordered", 0)
    # A standing person: never a decision, through loss, duplicates, garbage and the outage.
    assert r["decisions"] == 0
    assert not r["fault"]
    # The 1.5 s outage is longer than stale_ms: the model started afresh after it.
    assert r["after_outage"], "the intent state was not reset after the outage"


async def _restarts() -> dict[str, Any]:
    out: dict[str, Any] = {}
    async with LoopbackSystem(SystemConfig(seed=3)) as s:
        rd = s.robot
        assert rd is not None
        resets = count_resets(rd)
        await wait_for(lambda: frames(rd) > 50, 60, "first frames")
        # Human daemon restarted: a new session; the robot resets its state and goes on.
        old_session = rd.receiver.session_id
        n_resets = len(resets)
        t0 = time.monotonic()
        await s.restart_human()
        await wait_for(
            lambda: rd.receiver.session_id not in (None, old_session), 30, "the new session"
        )
        out["human_restart_total_s"] = time.monotonic() - t0
        out["new_session_resets"] = len(resets) - n_resets
        out["sessions_changed"] = rd.receiver.counters["sessions_changed"]
        # Robot daemon restarted on its fixed port: it subscribes again and FRAMEs flow.
        t1 = time.monotonic()
        await s.stop_robot()
        t_stopped = time.monotonic()
        rd2 = await s.start_robot()
        t_ready = time.monotonic()
        await wait_for(lambda: frames(rd2) > 10, 30, "frames after the robot restart")
        out["robot_down_s"] = t_stopped - t1
        out["robot_frames_after_ready_s"] = time.monotonic() - t_ready
        out["same_port"] = rd2._transport is not None and (
            rd2._transport.get_extra_info("sockname")[1] == s.robot_port
        )
        out["decisions"] = len(rd.state.decisions) + len(rd2.state.decisions)
    return out


@pytest.mark.slow
def test_daemon_restarts_new_session_resets_and_robot_resubscribes() -> None:
    r = asyncio.run(asyncio.wait_for(_restarts(), 150))
    print("restart timings (s):", {k: round(v, 3) for k, v in r.items() if k.endswith("_s")})
    assert r["sessions_changed"] == 1
    assert r["new_session_resets"] >= 1
    assert r["same_port"]
    # The robot listens on its old port and its next renewal reaches the same
    # human daemon: FRAMEs come back well within a lease (3 s; the goal is 1 s).
    assert r["robot_frames_after_ready_s"] < 3.0
    assert r["decisions"] == 0
