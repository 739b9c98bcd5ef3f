"""``hrc-robot bench load``: one robot daemon under many human streams at once.

A sender process pushes ``streams`` FRAME streams at ``rate_hz`` each (10 x 1 kHz
by default: ten times the glove's rate, each) at one robot daemon on loopback.
Stream 0 comes from the address the daemon subscribes to and runs the whole
path (decode, validation, features, LSTM step, decision); the others come from
other ports and are dropped as unknown senders after the address check, as
hostile or misconfigured peers would be. Meanwhile the servo process replays a
long trajectory on the sim arm.

Reported: datagrams sent vs counted by the daemon's receiver (loss at the
socket), the daemon process's CPU use, and the servo loop's lateness and
deadline misses against an idle baseline run of the same length in the same
invocation (the jitter goal is relative: the load must not make the tails
worse beyond noise; docs/servo.md).
"""

from __future__ import annotations

import asyncio
import json
import multiprocessing as mp
import os
import socket
import time
from dataclasses import asdict, dataclass, field
from multiprocessing.queues import Queue
from typing import Any

import numpy as np

from hrc.faults.system import free_udp_port, robot_config
from hrc.robot.daemon import RobotDaemon
from hrc.wire import FrameDatagram, encode_frame

_RCVBUF = 4 << 20


@dataclass
class LoadResult:
    streams: int
    rate_hz: float
    seconds: float
    sent: int = 0
    received: int = 0
    accepted: int = 0
    unknown_sender: int = 0
    other_drops: dict[str, int] = field(default_factory=dict)
    steps: int = 0
    cpu_pct: float = 0.0
    send_late_ticks: int = 0
    servo_load: dict[str, Any] = field(default_factory=dict)
    servo_idle: dict[str, Any] = field(default_factory=dict)

    @property
    def lost_at_socket(self) -> int:
        return self.sent - self.received


@dataclass(frozen=True)
class _Plan:
    streams: int
    rate_hz: float
    seconds: float
    target: tuple[str, int]
    human_port: int


def _sender(plan: _Plan, out: Queue[tuple[int, int]]) -> None:
    """Runs in its own process: ``streams`` sockets, one FRAME each per tick."""
    streams, rate_hz, seconds, target = plan.streams, plan.rate_hz, plan.seconds, plan.target
    human_port = plan.human_port
    socks = []
    for k in range(streams):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", human_port if k == 0 else 0))
        socks.append(s)
    period = round(1e9 / rate_hz)
    n_ticks = round(seconds * rate_hz)
    sent = late = 0
    t0 = time.monotonic_ns() + 50_000_000
    for i in range(n_ticks):
        deadline = t0 + i * period
        now = time.monotonic_ns()
        if now < deadline:
            time.sleep((deadline - now) / 1e9)
        elif now - deadline > period:
            late += 1  # the sender itself fell behind (a noisy host): counted, not hidden
        for k, s in enumerate(socks):
            t = time.monotonic_ns()
            data = encode_frame(
                FrameDatagram(
                    session_id=0x100 + k,
                    seq=i + 1,
                    t_send_ns=t,
                    t_glove_ns=t,
                    t_mocap_ns=t,
                    mocap_frame=i,
                    glove_counter=i,
                    pressures=(i % 50, 10, 20, 30, 40),
                    positions=tuple(float((i + j) % 100) for j in range(15)),
                )
            )
            s.sendto(data, target)
            sent += 1
    for s in socks:
        s.close()
    out.put((sent, late))


def _long_trajectory(seconds: float) -> np.ndarray[Any, Any]:
    n = round(seconds * 250)
    t = np.arange(n) / 250.0
    traj = np.zeros((n, 7))
    traj[:, 0] = 0.3 * (1 - np.cos(2 * np.pi * 0.25 * t))
    return traj


async def _one_run(streams: int, rate_hz: float, seconds: float) -> tuple[dict[str, Any], Any]:
    human_port = free_udp_port()
    rd = RobotDaemon(robot_config(("127.0.0.1", human_port), responses=False))
    task = asyncio.create_task(rd.run())
    await asyncio.wait_for(rd.ready.wait(), 60)
    transport = rd._transport  # the bench reads the daemon's own socket
    assert transport is not None
    sock = transport.get_extra_info("socket")
    target = transport.get_extra_info("sockname")[:2]
    # What a deployment sets with net.core.rmem_max; the daemon's default may be smaller.
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, _RCVBUF)
    rd.servo.send_trajectory(_long_trajectory(seconds + 2.0))
    await asyncio.sleep(0.5)
    ctx = mp.get_context("spawn")
    q: Queue[tuple[int, int]] = ctx.Queue()
    proc = None
    cpu0, wall0 = time.process_time(), time.monotonic()
    if streams:
        proc = ctx.Process(
            target=_sender,
            args=(_Plan(streams, rate_hz, seconds, target, human_port), q),
            daemon=True,
        )
        proc.start()
        await asyncio.to_thread(proc.join, seconds + 60)
        await asyncio.sleep(0.3)  # the last datagrams are read
    else:
        await asyncio.sleep(seconds)
    cpu = (time.process_time() - cpu0) / (time.monotonic() - wall0) * 100.0
    sent, late = await asyncio.to_thread(q.get, True, 10) if streams else (0, 0)
    rd.servo.heartbeat()
    info = {
        "sent": sent,
        "late": late,
        "cpu": cpu,
        "rc": dict(rd.receiver.counters),
        "steps": rd.state.steps,
        "servo": dict(rd.servo.last_stats),
    }
    rd.stop()
    await asyncio.wait_for(task, 30)
    return info, proc


def run(streams: int = 10, rate_hz: float = 1000.0, seconds: float = 10.0) -> LoadResult:
    """Idle baseline, then the load, each ``seconds`` long, on the same host."""
    res = LoadResult(streams=streams, rate_hz=rate_hz, seconds=seconds)
    idle, _ = asyncio.run(_one_run(0, rate_hz, seconds))
    res.servo_idle = idle["servo"]
    load, _ = asyncio.run(_one_run(streams, rate_hz, seconds))
    rc = load["rc"]
    res.sent, res.send_late_ticks = load["sent"], load["late"]
    res.received = rc.get("datagrams", 0) - rc.get("control", 0)
    res.accepted = rc.get("frames", 0)
    res.unknown_sender = rc.get("drop_unknown_sender", 0)
    res.other_drops = {
        k: v for k, v in rc.items() if k.startswith("drop_") and k != "drop_unknown_sender"
    }
    res.steps = load["steps"]
    res.cpu_pct = round(load["cpu"], 1)
    res.servo_load = load["servo"]
    return res


def format_table(r: LoadResult) -> str:
    def servo_line(name: str, s: dict[str, Any]) -> str:
        late = s.get("lateness_us", {})
        nan = float("nan")
        return (
            f"servo {name:5}  ticks {s.get('ticks', 0):>6}  misses {s.get('deadline_misses', 0):>4}"
            f"  stalls {s.get('stalls', 0):>3}  late p50 {late.get('p50', nan):7.1f}"
            f"  p99 {late.get('p99', nan):8.1f}  p99.9 {late.get('p99.9', nan):8.1f}"
            f"  max {late.get('max', nan):8.1f} us"
        )

    return "\n".join(
        [
            f"{r.streams} streams x {r.rate_hz:g} Hz for {r.seconds:g} s (pid {os.getpid()})",
            (
                f"sent {r.sent}, counted by the receiver {r.received}, lost at the socket "
                f"{r.lost_at_socket}; accepted {r.accepted} (LSTM steps {r.steps}), unknown "
                f"sender {r.unknown_sender}, other drops {r.other_drops or 0}; sender late "
                f"ticks {r.send_late_ticks}"
            ),
            f"robot daemon CPU {r.cpu_pct:.1f} % of a core (servo process not included)",
            servo_line("idle", r.servo_idle),
            servo_line("load", r.servo_load),
        ]
    )


def to_json(r: LoadResult) -> str:
    return json.dumps(asdict(r) | {"lost_at_socket": r.lost_at_socket}, indent=2)
