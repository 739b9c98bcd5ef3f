"""``hrc-robot demo``: the whole system on this machine, no hardware, no network.

The xArm controller emulator runs as its own process (``hrc-robot sim-arm``,
free ports) and the unmodified xArm SDK drives it from the servo process; the
human daemon runs the emulated glove on a real pty and the simulated hand; the
robot daemon runs the bundled intent model and response ProMPs. A scripted
person stands, waves, stands, grabs, stands. The demo shows what is recognised
and what the arm does, and passes only if each gesture got its own response,
once, and the arm moved at no other time.
"""

from __future__ import annotations

import asyncio
import json
import signal
import socket
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hrc.errors import HrcError
from hrc.human.config import HumanConfig, NetworkConfig, SimGloveConfig
from hrc.human.daemon import HumanDaemon
from hrc.mocap.config import OcclusionConfig, SimMocapConfig
from hrc.mocap.sim import GestureSchedule, Segment
from hrc.models import INTENT, RESPONSES, bundled
from hrc.robot.config import (
    IntentConfig,
    ResponsesConfig,
    RobotConfig,
    RobotNetworkConfig,
    XArmConfig,
)
from hrc.robot.daemon import RobotDaemon
from hrc.xarm.record import read_records

#: Seconds of stand before the first gesture: the robot's subscription and the
#: model's state settle.
LEAD_S = 4.0
GRACE_S = 1.5  # a decision may come this long after its gesture ended


def demo_schedule(seed: int = 0) -> GestureSchedule:
    """Stand, wave, stand, grab, stand: each response has time to finish."""
    segs: list[Segment] = []
    t = 0.0
    for gesture, dur, kw in (
        ("stand", LEAD_S, {"speed": 0.3, "amplitude": 4.0}),
        ("wave", 3.0, {"speed": 2.0, "amplitude": 90.0}),
        ("stand", 8.0, {"speed": 0.3, "amplitude": 4.0}),
        ("grab", 3.5, {"speed": 1.0, "amplitude": 1.0, "target_mm": (150.0, 80.0)}),
        ("stand", 8.0, {"speed": 0.3, "amplitude": 4.0}),
    ):
        segs.append(Segment(gesture, t, dur, **kw))  # type: ignore[arg-type]
        t += dur
    return GestureSchedule(tuple(segs), seed)


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class DemoResult:
    decisions: list[tuple[str, float, float]] = field(default_factory=list)  # gesture, t, p
    responses: list[tuple[str, bool, int]] = field(default_factory=list)  # gesture, ok, code
    expected: list[str] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    servo_commands: int = 0
    commands_outside: int = 0
    frames: int = 0

    @property
    def ok(self) -> bool:
        return not self.problems


class _SimArmProcess:
    """``hrc-robot sim-arm`` on free ports, recording every command."""

    def __init__(self, record: Path) -> None:
        self.record = record
        self.proc: asyncio.subprocess.Process | None = None
        self.ports: dict[str, int] = {}

    async def start(self) -> dict[str, int]:
        self.proc = await asyncio.create_subprocess_exec(
            sys.executable,
            "-m",
            "hrc.cli.robot",
            "sim-arm",
            "--port",
            "0",
            "--record",
            str(self.record),
            stdout=asyncio.subprocess.PIPE,
        )
        assert self.proc.stdout is not None
        line = await asyncio.wait_for(self.proc.stdout.readline(), 30)
        if not line:
            raise HrcError("the xArm emulator did not start")
        self.ports = json.loads(line)
        return self.ports

    async def stop(self) -> None:
        if self.proc is not None and self.proc.returncode is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                await asyncio.wait_for(self.proc.wait(), 10)
            except TimeoutError:
                self.proc.kill()
                await self.proc.wait()


def _configs(human_port: int, arm_ports: dict[str, int]) -> tuple[HumanConfig, RobotConfig]:
    human = HumanConfig(
        glove=SimGloveConfig(seed=0, period_s=0.0115),
        mocap=SimMocapConfig(seed=0, occlusion_rate_hz=0.5),
        occlusion=OcclusionConfig(),
        network=NetworkConfig(bind_host="127.0.0.1", bind_port=human_port),
    )
    robot = RobotConfig(
        intent=IntentConfig(model=str(bundled(INTENT))),
        network=RobotNetworkConfig(human_port=human_port),
        responses=ResponsesConfig(**{g: str(bundled(f)) for g, f in RESPONSES.items()}),
        arm=XArmConfig(
            host="127.0.0.1",
            control_port=arm_ports["control"],
            report_port=arm_ports["rich"],
            report_real_port=arm_ports["real"],
            report_normal_port=arm_ports["normal"],
        ),
    )
    return human, robot


async def run_demo(say: Callable[[str], None] = print) -> DemoResult:
    schedule = demo_schedule()
    result = DemoResult(expected=[s.gesture for s in schedule.segments if s.gesture != "stand"])
    with tempfile.TemporaryDirectory(prefix="hrc-demo-") as tmp:
        record = Path(tmp) / "arm-commands.npz"
        arm = _SimArmProcess(record)
        ports = await arm.start()
        say(f"xArm emulator (hrc-robot sim-arm) on 127.0.0.1:{ports['control']}")
        human_cfg, robot_cfg = _configs(_free_udp_port(), ports)
        rd = RobotDaemon(robot_cfg)
        rt = asyncio.create_task(rd.run())
        hd: HumanDaemon | None = None
        ht: asyncio.Task[None] | None = None
        try:
            await asyncio.wait_for(rd.ready.wait(), 60)
            say("robot daemon: bundled intent model, wave/grab ProMPs, servo process on the xArm")
            hd = HumanDaemon(human_cfg, schedule=schedule)
            ht = asyncio.create_task(hd.run())
            await asyncio.wait_for(hd.ready.wait(), 30)
            t0 = time.monotonic()
            say(
                "human daemon: glove emulator on a pty + simulated hand; the person "
                + ", ".join(f"{s.gesture} {s.duration_s:g} s" for s in schedule.segments)
            )
            await _follow(rd, schedule, t0, say, result)
        finally:
            if hd is not None and ht is not None:
                hd.stop()
                await asyncio.wait_for(ht, 30)
            rd.stop()
            await asyncio.wait_for(rt, 30)
            await arm.stop()
        _judge(rd, schedule, record, result)
    return result


async def _follow(
    rd: RobotDaemon,
    schedule: GestureSchedule,
    t0: float,
    say: Callable[[str], None],
    result: DemoResult,
) -> None:
    seen_d = seen_r = 0
    seg_now = None
    end = t0 + schedule.duration_s
    while time.monotonic() < end or rd.state.running:
        if time.monotonic() > end + 30:
            result.problems.append("a response did not finish within 30 s")
            break
        t = time.monotonic() - t0
        seg = schedule.segment_at(min(t, schedule.duration_s - 1e-6))
        if seg is not None and seg is not seg_now:
            seg_now = seg
            say(f"{t:6.2f} s  person: {seg.gesture}")
        for d in rd.state.decisions[seen_d:]:
            p = max(float(x) for x in d.probs)
            result.decisions.append((d.gesture, time.monotonic() - t0, p))
            say(f"{t:6.2f} s  recognised {d.gesture} (p = {p:.2f}): the arm responds")
        seen_d = len(rd.state.decisions)
        for r in rd.servo.results[seen_r:]:
            g = rd.state.responses[len(result.responses)][0] if rd.state.responses else "?"
            result.responses.append((g, r.arm_error == 0 and not r.stopped, r.arm_error))
            say(
                f"{t:6.2f} s  arm: {g} response done, {r.rows_sent} ticks at 250 Hz"
                + (f", ERROR {r.arm_error}: {r.arm_message}" if r.arm_error else "")
            )
        seen_r = len(rd.servo.results)
        if rd.state.fault:
            result.problems.append(f"robot daemon fault: {rd.state.fault}")
            break
        await asyncio.sleep(0.05)
    result.frames = rd.receiver.counters["frames"]


def _judge(
    rd: RobotDaemon, schedule: GestureSchedule, record: Path, result: DemoResult
) -> None:
    got = [g for g, _, _ in result.decisions]
    if got != result.expected:
        result.problems.append(f"decisions {got}, expected {result.expected}")
    if [g for g, _, _ in result.responses] != result.expected or not all(
        ok for _, ok, _ in result.responses
    ):
        result.problems.append(f"responses {result.responses}")
    if not record.is_file():
        result.problems.append("the emulator wrote no command recording")
        return
    # The arm may move only inside a response's run (approach, trajectory, braking).
    windows = [(r.t0_ns - 4_000_000, r.t0_ns + r.duration_ns + 8_000_000) for r in rd.servo.results]
    servo_t = np.array([r.t_ns for r in read_records(record) if r.code == 29], dtype=np.int64)
    inside = np.zeros(len(servo_t), dtype=bool)
    for a, b in windows:
        inside |= (servo_t >= a) & (servo_t <= b)
    result.servo_commands = len(servo_t)
    result.commands_outside = int(np.sum(~inside))
    if result.commands_outside:
        result.problems.append(f"{result.commands_outside} servo commands outside any response")
    if result.servo_commands == 0:
        result.problems.append("the emulator received no servo command")


def main() -> int:
    def say(line: str) -> None:
        print(line, flush=True)

    say("hrc demo: glove + mocap -> UDP -> intent LSTM -> ProMP -> xArm (all emulated)")
    result = asyncio.run(run_demo(say))
    say("")
    say(
        f"summary: {result.frames} FRAMEs, decisions "
        f"{[g for g, _, _ in result.decisions]}, responses "
        f"{[(g, 'ok' if ok else f'error {c}') for g, ok, c in result.responses]}, "
        f"{result.servo_commands} servo commands at the emulator "
        f"({result.commands_outside} outside a response)"
    )
    if result.ok:
        say("demo: OK (each gesture got its response, and nothing else moved)")
        return 0
    for p in result.problems:
        say(f"demo: FAILED: {p}")
    return 1

