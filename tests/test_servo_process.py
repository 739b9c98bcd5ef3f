"""The servo process: runs trajectories, and exits when its parent dies."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
from functools import partial
from pathlib import Path

import numpy as np
from conftest import wait_until

from hrc.robot.arm.sim import SimArm
from hrc.robot.servo.process import ServoProcess, ServoProcessConfig

ROOT = Path(__file__).resolve().parents[1]

# parent_timeout_s: generous, a loaded CI host may starve the parent for a while
PARENT = """
import sys, time
from functools import partial
import numpy as np
from hrc.robot.arm.sim import SimArm
from hrc.robot.servo.process import ServoProcess, ServoProcessConfig
sp = ServoProcess(partial(SimArm, q0=[0.0] * 7), ServoProcessConfig(parent_timeout_s=3.0))
sp.start()
print(sp.process.pid, flush=True)
sp.send_trajectory(np.zeros((250 * 60, 7)))  # a minute: only the parent's death ends it
while True:
    sp.heartbeat()
    time.sleep(0.05)
"""


def gone(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, IndexError):
        return True
    return state in {"Z", "X"}  # a zombie nobody reaped has exited too


def test_runs_a_trajectory_and_reports():
    sp = ServoProcess(partial(SimArm, q0=[0.0] * 7), ServoProcessConfig())
    sp.start()
    try:
        sp.send_trajectory(np.zeros((50, 7)))
        wait_until(lambda: (sp.heartbeat(), sp.results)[1], what="the result")
        assert sp.results[0].rows_sent == 50
        assert sp.child_alive()
        ticks = sp.last_stats["ticks"]
        assert isinstance(ticks, int) and ticks > 0  # stats come with the heartbeats
    finally:
        sp.close()
    assert not sp.process.is_alive()


def test_child_exits_when_the_parent_is_killed():
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    parent = subprocess.Popen(
        [sys.executable, "-c", PARENT], cwd=ROOT, env=env, stdout=subprocess.PIPE, text=True
    )
    child = 0
    try:
        assert parent.stdout is not None
        child = int(parent.stdout.readline())
        assert not gone(child)
        parent.send_signal(signal.SIGKILL)
        parent.wait(30)
        wait_until(lambda: gone(child), what="the child to exit after its parent")
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait()
        if child and not gone(child):
            with contextlib.suppress(ProcessLookupError):
                os.kill(child, signal.SIGKILL)
