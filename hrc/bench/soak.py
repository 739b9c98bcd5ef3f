"""``hrc-robot soak --minutes N``: the full demo loop for a long time, watched.

The whole system on loopback (``hrc.faults.system.LoopbackSystem``: human daemon
with the emulated glove and hand, a mildly lossy relay, the robot daemon with
the bundled model and ProMPs, the sim arm in the servo process) plays a person
who stands, waves, stands, grabs, stands, over and over. Every ``sample_s`` it
records this process's resident memory, its open file descriptors, its child
processes and the counters; at the end it checks that memory is flat (the last
quarter's median within ``rss_slack_mb`` of the second quarter's), that no file
descriptor or process leaked, and that the counters agree with each other.
"""

from __future__ import annotations

import asyncio
import json
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from hrc.faults.model import FaultSpec
from hrc.faults.system import LoopbackSystem, SystemConfig
from hrc.mocap.sim import GestureSchedule, Segment

CYCLE: tuple[tuple[str, float, dict[str, Any]], ...] = (
    ("stand", 6.0, {"speed": 0.3, "amplitude": 4.0}),
    ("wave", 3.0, {"speed": 2.0, "amplitude": 90.0}),
    ("stand", 8.0, {"speed": 0.3, "amplitude": 4.0}),
    ("grab", 3.5, {"speed": 1.0, "amplitude": 1.0, "target_mm": (150.0, 80.0)}),
    ("stand", 8.0, {"speed": 0.3, "amplitude": 4.0}),
)


def soak_schedule(seconds: float, seed: int = 0) -> GestureSchedule:
    """The demo's cycle repeated to cover ``seconds`` (and a long stand after)."""
    segs: list[Segment] = []
    t = 0.0
    while t < seconds:
        for gesture, dur, kw in CYCLE:
            segs.append(Segment(gesture, t, dur, **kw))  # type: ignore[arg-type]
            t += dur
    segs.append(Segment("stand", t, 3600.0, speed=0.3, amplitude=4.0))
    return GestureSchedule(tuple(segs), seed)


def rss_mb(pid: int | str = "self") -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def open_fds() -> int:
    return len(os.listdir("/proc/self/fd"))


def children() -> list[int]:
    out: list[int] = []
    for task in Path("/proc/self/task").iterdir():
        with_kids = (task / "children").read_text().split()
        out += [int(p) for p in with_kids]
    return sorted(set(out))


@dataclass
class SoakResult:
    minutes: float
    samples: list[dict[str, Any]] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    gestures_played: int = 0
    final: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return not self.problems


def _singletons() -> tuple[set[int], set[int]]:
    """multiprocessing's resource tracker: one process and one pipe, started on the
    first spawn and kept for the interpreter's life (not a leak)."""
    from multiprocessing import resource_tracker  # noqa: PLC0415

    tracker = resource_tracker._resource_tracker
    fd, pid = getattr(tracker, "_fd", None), getattr(tracker, "_pid", None)
    return ({fd} if fd is not None else set()), ({pid} if pid is not None else set())


def open_fd_set() -> set[int]:
    return {int(f) for f in os.listdir("/proc/self/fd")}


async def _soak(minutes: float, sample_s: float, seed: int, res: SoakResult) -> None:
    seconds = minutes * 60.0
    cfg = SystemConfig(
        schedule=soak_schedule(seconds, seed), down=FaultSpec(loss=0.01, jitter_s=0.002), seed=seed
    )
    t0 = time.monotonic()
    async with LoopbackSystem(cfg) as s:
        rd = s.robot
        assert rd is not None
        while time.monotonic() - t0 < seconds:
            await asyncio.sleep(min(sample_s, max(0.0, seconds - (time.monotonic() - t0))))
            st = rd.status()
            res.samples.append(
                {
                    "t_s": round(time.monotonic() - t0, 1),
                    "rss_mb": round(rss_mb(), 1),
                    "servo_rss_mb": round(rss_mb(rd.servo.process.pid or 0), 1)
                    if rd.servo.process.is_alive()
                    else None,
                    "fds": open_fds(),
                    "children": len(children()),
                    "frames": st["frames"],
                    "steps": st["steps"],
                    "decisions": st["decisions"],
                    "responses": len(rd.state.responses),
                    "fault": st["fault"],
                }
            )
            if st["fault"]:
                res.problems.append(f"robot daemon fault: {st['fault']}")
                break
        res.gestures_played = sum(
            1 for g in cfg.schedule.segments if g.gesture != "stand" and g.end_s <= seconds
        )
        while rd.state.running and time.monotonic() - t0 < seconds + 30:
            await asyncio.sleep(0.1)
        rd.servo.heartbeat()
        res.final = {
            "status": {k: v for k, v in rd.status().items() if k != "servo"},
            "results": len(rd.servo.results),
            "responses": len(rd.state.responses),
            "relay": s.relay.counters if s.relay is not None else {},
        }
        _check_counters(rd.status(), len(rd.servo.results), len(rd.state.responses), res)


def _check_counters(st: dict[str, Any], results: int, responses: int, res: SoakResult) -> None:
    if st["steps"] != st["frames"]:
        res.problems.append(f"{st['steps']} LSTM steps for {st['frames']} accepted frames")
    if results != responses:
        res.problems.append(f"{responses} responses sent, {results} results back")
    if st["decisions"] > 2 * max(1, res.gestures_played):
        res.problems.append(f"{st['decisions']} decisions for {res.gestures_played} gestures")


def _check_leaks(
    res: SoakResult, fds_before: set[int], kids_before: list[int], slack: float
) -> None:
    one_fd, one_pid = _singletons()
    fds_after = open_fd_set() - one_fd
    if fds_after - fds_before:
        res.problems.append(f"file descriptors left open: {sorted(fds_after - fds_before)}")
    leaked = sorted(set(children()) - set(kids_before) - one_pid)
    if leaked:
        res.problems.append(f"child processes left behind: {leaked}")
    rss = [x["rss_mb"] for x in res.samples]
    if len(rss) >= 8:
        q = len(rss) // 4
        early = sorted(rss[q : 2 * q])[q // 2]
        late = sorted(rss[3 * q :])[len(rss[3 * q :]) // 2]
        if late - early > slack:
            res.problems.append(f"memory grew {early:.1f} -> {late:.1f} MB")
    fds = [x["fds"] for x in res.samples]
    if len(fds) >= 4 and max(fds[len(fds) // 2 :]) > max(fds[: len(fds) // 2]) + 2:
        res.problems.append(f"file descriptors grew during the run: {fds[0]} -> {fds[-1]}")


def run(
    minutes: float = 30.0, *, sample_s: float = 10.0, seed: int = 0, rss_slack_mb: float = 8.0
) -> SoakResult:
    """Leaks are judged after the event loop is closed: what is left is leaked."""
    res = SoakResult(minutes=minutes)
    fds_before, kids_before = open_fd_set(), children()
    asyncio.run(_soak(minutes, sample_s, seed, res))
    time.sleep(0.3)  # the last children are reaped
    _check_leaks(res, fds_before, kids_before, rss_slack_mb)
    return res


def format_table(r: SoakResult) -> str:
    lines = [
        (
            f"{'t s':>7} {'rss MB':>7} {'servo MB':>8} {'fds':>4} {'kids':>4} "
            f"{'frames':>8} {'decisions':>9} {'responses':>9}"
        )
    ]
    for x in r.samples:
        lines.append(
            f"{x['t_s']:>7} {x['rss_mb']:>7} {x['servo_rss_mb'] or '-':>8} {x['fds']:>4} "
            f"{x['children']:>4} {x['frames']:>8} {x['decisions']:>9} {x['responses']:>9}"
        )
    lines.append(f"gestures played {r.gestures_played}; {'OK' if r.ok else 'FAILED'}")
    lines += [f"problem: {p}" for p in r.problems]
    return "\n".join(lines)


def to_json(r: SoakResult) -> str:
    return json.dumps(asdict(r) | {"ok": r.ok}, indent=2, default=str)
