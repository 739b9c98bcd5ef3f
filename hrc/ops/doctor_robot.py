"""``hrc-robot doctor``: the robot PC before a session (checks in ``hrc.ops.doctor``).

Real-time scheduling and locked memory for the servo process, the CPU
governor, the servo loop's own lateness over a few seconds against the goal
(no command more than ``MISS_NS`` late at p99, no stall), the arm's control
port, the human daemon (status and clock pings), and the system clock.
"""

from __future__ import annotations

import asyncio
import math
import threading

import numpy as np

from hrc.errors import ConfigError, TransportError
from hrc.human.status_client import query_status
from hrc.ops.doctor import (
    Check,
    Level,
    check_cpu_governor,
    check_memlock,
    check_ntp,
    check_rt_scheduling,
    check_tcp,
)
from hrc.ops.peer import ping
from hrc.robot.arm.sim import SimArm
from hrc.robot.config import RobotConfig, XArmConfig
from hrc.robot.servo.clock import realtime_setup
from hrc.robot.servo.limits import JointLimits
from hrc.robot.servo.loop import ServoLoop
from hrc.robot.servo.process import ServoProcessConfig
from hrc.robot.servo.stats import MISS_NS, ServoStats
from hrc.security import client_trailer
from hrc.wire import CRC32, Trailer

#: Round trips to the human daemon above this are worth fixing (FRAMEs arrive at 87 Hz).
RTT_WARN_NS = 2_000_000
XARM_CONTROL_PORT = 502


def measure_servo(seconds: float, period_ns: int, *, realtime: bool) -> dict[str, float]:
    """The servo loop holding still on the sim arm for ``seconds``: lateness and stalls.

    Runs on its own thread, at SCHED_FIFO when ``realtime`` and permitted (the
    thread ends afterwards; memory is not locked in this process).
    """
    rows = max(2, round(seconds * 1e9 / period_ns))
    traj = np.zeros((rows, 7))
    out: dict[str, float] = {}

    def run() -> None:
        rt = (
            realtime_setup(ServoProcessConfig().priority, None, lock_memory=False)
            if realtime
            else {}
        )
        stats = ServoStats()
        loop = ServoLoop(SimArm(q0=traj[0]), JointLimits(), period_ns, stats)
        loop.run_trajectory(traj, stop_event=threading.Event())
        out.update({f"lateness_{k}_us": v for k, v in stats.lateness.summary_us().items()})
        out["stalls"] = float(stats.stalls)
        out["misses"] = float(stats.misses)
        out["ticks"] = float(stats.ticks)
        out["sched_fifo"] = float(bool(rt.get("sched_fifo")))

    t = threading.Thread(target=run, name="doctor-servo")
    t.start()
    t.join()
    return out


def servo_check(m: dict[str, float], *, realtime: bool) -> Check:
    name = "servo loop lateness"
    p99, top = m.get("lateness_p99_us", math.nan), m.get("lateness_max_us", math.nan)
    goal_us = MISS_NS / 1e3
    found = (
        f"{m.get('ticks', 0):.0f} ticks: p50 {m.get('lateness_p50_us', math.nan):.0f} us,"
        f" p99 {p99:.0f} us, max {top:.0f} us, {m.get('misses', 0):.0f} over {goal_us:.0f} us,"
        f" {m.get('stalls', 0):.0f} stalls"
        + (", SCHED_FIFO" if m.get("sched_fifo") else ", not real-time")
    )
    fix = (
        "give the servo process the CPU: [servo] realtime = true (run under"
        " hrc-robot.service for its limits), the performance governor, no other load on"
        " the robot PC; a PREEMPT_RT kernel (linux-image-rt-amd64) and an isolated core"
        " (isolcpus=) narrow the tail (docs/performance.md)"
    )
    if not math.isfinite(p99) or p99 >= goal_us:
        return Check(name, Level.FAIL, found + f"; goal: p99 < {goal_us:.0f} us", fix)
    if m.get("misses", 0) or m.get("stalls", 0) or (realtime and not m.get("sched_fifo")):
        return Check(name, Level.WARN, found, fix)
    return Check(name, Level.OK, found)


async def human_checks(
    host: str, port: int, *, timeout_s: float = 1.0, trailer: Trailer = CRC32
) -> list[Check]:
    """The human daemon answers status, and its clock over pings (sealed with ``trailer``)."""
    fix = (
        f"start hrc-human on {host} (systemctl start hrc-human), add this host to its"
        f" network.allow, and let UDP {port} through the firewall"
    )
    try:
        st = await query_status(host, port, timeout_s=timeout_s, trailer=trailer)
    except TransportError as exc:
        return [Check("human daemon", Level.FAIL, str(exc), fix)]
    c = st.counters
    found = (
        f"{host}:{port} up {st.uptime_s:.0f} s, glove {c.get('glove_rate_hz', '?')} Hz,"
        f" mocap {c.get('mocap_rate_hz', '?')} Hz"
    )
    out = [Check("human daemon", Level.OK, found)]
    try:
        samples = await ping(host, port, timeout_s=timeout_s, trailer=trailer)
    except TransportError as exc:
        out.append(Check("clock offset", Level.FAIL, str(exc), fix))
        return out
    best = min(samples, key=lambda s: s.rtt_ns)
    offsets = [s.offset_ns for s in samples if s.rtt_ns <= 2 * best.rtt_ns]
    spread = (max(offsets) - min(offsets)) / 1e3
    found = (
        f"offset {best.offset_ns / 1e6:+.3f} ms between the monotonic clocks (the daemons"
        f" correct it), best round trip {best.rtt_ns / 1e3:.0f} us, spread {spread:.0f} us,"
        f" {len(samples)} pongs"
    )
    if best.rtt_ns > RTT_WARN_NS:
        out.append(
            Check(
                "clock offset",
                Level.WARN,
                found,
                "a wired link between the two PCs (one switch, no Wi-Fi); FRAMEs"
                " arrive late by about half the round trip",
            )
        )
    else:
        out.append(Check("clock offset", Level.OK, found))
    return out


def arm_check(cfg: RobotConfig, *, timeout_s: float = 1.0) -> Check:
    arm = cfg.arm
    if not isinstance(arm, XArmConfig):
        return Check("arm", Level.OK, 'simulated arm (arm.kind = "sim")')
    port = arm.control_port or XARM_CONTROL_PORT
    return check_tcp(
        "arm",
        arm.host,
        port,
        timeout_s=timeout_s,
        fix=(
            f"power the control box and check the cable; this PC needs an address in"
            f" {arm.host}'s subnet (e.g. 192.168.1.100/24 for the default 192.168.1.185)"
            " and no other program connected in servo mode"
        ),
    )


def robot_checks(cfg: RobotConfig, *, seconds: float = 3.0, timeout_s: float = 1.0) -> list[Check]:
    """Every robot-side check; ``seconds`` = 0 skips the servo measurement."""
    prio = ServoProcessConfig().priority
    out = [
        check_rt_scheduling(prio),
        check_memlock(),
        check_cpu_governor(),
    ]
    if seconds > 0:
        period_ns = int(cfg.servo.period_ms * 1e6)
        out.append(
            servo_check(
                measure_servo(seconds, period_ns, realtime=cfg.servo.realtime),
                realtime=cfg.servo.realtime,
            )
        )
    if not cfg.servo.realtime:
        out.append(
            Check(
                "servo.realtime",
                Level.WARN,
                "false in the configuration",
                "[servo] realtime = true for SCHED_FIFO + mlockall in the servo process",
            )
        )
    out.append(arm_check(cfg, timeout_s=timeout_s))
    net = cfg.network
    try:
        trailer = client_trailer(cfg.security)
    except ConfigError as exc:
        out.append(Check("key file", Level.FAIL, str(exc), "run doctor as the daemon's user"))
        trailer = CRC32  # still check the rest; the human daemon will not answer
    out += asyncio.run(
        human_checks(net.human_host, net.human_port, timeout_s=timeout_s, trailer=trailer)
    )
    out.append(check_ntp())
    return out


__all__ = ["arm_check", "human_checks", "measure_servo", "robot_checks", "servo_check"]
