"""``bench xarm``: the real xArm SDK against our controller emulator, in one run.

The emulator runs as its own process (``hrc-robot sim-arm --port 0``), as a
controller would. Measured through our ``xarm`` backend (one blocking
``set_servo_angle_j`` per command; the SDK waits for every reply and holds one
lock, so there is nothing to pipeline on one connection):

* back to back: the round trip and the highest command rate the SDK reaches;
* paced at 250 Hz on absolute deadlines, gripper only on change (ours);
* paced at 250 Hz with a gripper command every tick (the thesis' replay), the
  baseline: every tick then costs the gripper's RS485 round trips too.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from typing import Any

import numpy as np

from hrc.bench.stats import summary
from hrc.robot.arm.xarm import XArm, XArmSettings
from hrc.robot.servo.clock import sleep_until
from hrc.xarm.sdk_ports import XArmPorts

PERIOD_NS = 4_000_000


def _emulator() -> tuple[subprocess.Popen[str], XArmPorts]:
    proc = subprocess.Popen(  # our own CLI, fixed arguments
        [sys.executable, "-m", "hrc.cli.robot", "sim-arm", "--port", "0"],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None
    ports = json.loads(proc.stdout.readline())
    return proc, XArmPorts(ports["control"], ports["normal"], ports["rich"], ports["real"])


def _path(n: int) -> np.ndarray:
    t = np.arange(n) * PERIOD_NS / 1e9
    q = np.zeros((n, 6))
    q[:, 0] = 0.2 * (1 - np.cos(2 * np.pi * 0.25 * t))
    return q


def _paced(arm: XArm, q: np.ndarray, gripper_every_tick: bool) -> dict[str, Any]:
    rtt: list[float] = []
    t0 = time.monotonic_ns() + PERIOD_NS
    times: list[int] = []
    for k, row in enumerate(q):
        sleep_until(t0 + k * PERIOD_NS)
        times.append(time.monotonic_ns())
        rtt.append(arm.servo_j(row) / 1e3)
        if gripper_every_tick:
            arm.set_gripper(400.0 + (k % 2))
        elif k == len(q) // 2:
            arm.set_gripper(600.0)  # one change mid-way, as our loop sends it
    gaps = np.diff(np.asarray(times)) / 1e6
    span = (times[-1] - times[0]) / 1e9
    return {
        "rtt_us": summary(rtt),
        "rate_hz": (len(times) - 1) / span,
        "interval_ms": summary(gaps.tolist()),
        "late_ticks_pct": float(100.0 * np.mean(gaps > 8.0)),
    }


def run(commands: int = 2000) -> dict[str, Any]:
    proc, ports = _emulator()
    try:
        arm = XArm(XArmSettings(host="127.0.0.1", ports=ports))
        arm.connect()
        try:
            q = _path(commands)
            rtt = []
            w0 = time.monotonic()
            for _ in range(commands):
                # One pose, repeated: faster than 250 Hz a moving path would be
                # a joint-speed violation (C24), as on a real controller.
                rtt.append(arm.servo_j(q[0]) / 1e3)
            wall = time.monotonic() - w0
            back = {"rtt_us": summary(rtt), "rate_hz": commands / wall}
            time.sleep(0.1)
            ours = _paced(arm, q, gripper_every_tick=False)
            # Back along the same path: it starts where ours ended (no jump).
            thesis = _paced(arm, q[::-1][: commands // 4], gripper_every_tick=True)
            errors = arm.error_code
        finally:
            arm.close()
    finally:
        proc.terminate()
        proc.wait(10)
    return {
        "commands": commands,
        "back_to_back": back,
        "ours_250hz_gripper_on_change": ours,
        "thesis_250hz_gripper_every_tick": thesis,
        "arm_error": errors,
    }


def format_table(r: dict[str, Any]) -> str:
    b = r["back_to_back"]
    lines = [
        f"xArm SDK against the emulator (its own process), {r['commands']} commands",
        f"{'':<38} {'rtt p50':>8} {'p99':>8} {'max':>8} {'Hz':>8} {'int p99':>8} {'>8ms %':>7}",
        (
            f"{'back to back (blocking call)':<38} {b['rtt_us']['p50']:>8.0f} "
            f"{b['rtt_us']['p99']:>8.0f} {b['rtt_us']['max']:>8.0f} {b['rate_hz']:>8.0f}"
        ),
    ]
    for name, key in (
        ("250 Hz, gripper on change (ours)", "ours_250hz_gripper_on_change"),
        ("250 Hz, gripper every tick (thesis)", "thesis_250hz_gripper_every_tick"),
    ):
        d = r[key]
        lines.append(
            f"{name:<38} {d['rtt_us']['p50']:>8.0f} {d['rtt_us']['p99']:>8.0f} "
            f"{d['rtt_us']['max']:>8.0f} {d['rate_hz']:>8.1f} {d['interval_ms']['p99']:>8.2f} "
            f"{d['late_ticks_pct']:>7.2f}"
        )
    ours, th = r["ours_250hz_gripper_on_change"], r["thesis_250hz_gripper_every_tick"]
    lines.append(
        f"rate ours / thesis: {ours['rate_hz'] / th['rate_hz']:.2f}x; "
        "rtt in us, interval in ms between servo commands"
    )
    return "\n".join(lines)


def to_json(r: dict[str, Any]) -> str:
    return json.dumps(r, indent=2, sort_keys=True)
