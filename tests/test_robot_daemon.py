"""The robot daemon end to end on loopback: the human daemon (emulated glove on a
pty + simulated hand) -> FRAMEs -> validation -> LSTM steps -> decisions -> the
servo process with the sim arm; and its supervision of the servo process."""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from conftest import async_wait_until, free_port

from hrc.human.config import load_human_config
from hrc.human.daemon import HumanDaemon
from hrc.robot.config import load_robot_config
from hrc.robot.daemon import RobotDaemon
from hrc.robot.intent.build import random_weights, save_model
from hrc.robot.intent.model_spec import ModelSpec
from hrc.robot.promp import fit_promp

REPO = Path(__file__).resolve().parents[1]




def demos(n: int = 3) -> list[np.ndarray]:
    out = []
    for k in range(n):
        t = np.linspace(0.0, 1.0, 200 + 20 * k)[:, None]
        s = 10 * t**3 - 15 * t**4 + 6 * t**5  # minimum jerk
        q0 = np.zeros(7)
        q1 = np.array([0.2, -0.1, -0.3, 0.1, 0.2, 0.0, 400.0]) * (1 + 0.05 * k)
        out.append(q0 + (q1 - q0) * s)
    return out


def setup(tmp: Path, *, threshold: float) -> tuple[Path, Path]:
    human_port = free_port()
    human = tmp / "human.toml"
    human.write_text(
        (REPO / "daemons" / "human-sim.toml")
        .read_text()
        .replace("bind_port = 47700", f"bind_port = {human_port}")
    )
    save_model(tmp / "intent.onnx", random_weights(seed=1), ModelSpec())
    fit_promp(demos()).save(tmp / "wave.npz")
    robot = tmp / "robot.toml"
    robot.write_text(
        f"""
[network]
human_host = "127.0.0.1"
human_port = {human_port}
lease_ms = 3000

[intent]
model = "intent.onnx"
threshold = {threshold}
min_time_s = 0.02
refractory_s = 0.5

[responses]
wave = "wave.npz"
grab = "wave.npz"
"""
    )
    return human, robot


async def _run_pair(
    human: Path, robot: Path, until: Callable[[RobotDaemon], object], *, kill_servo: bool = False
) -> dict:
    """Both daemons until ``until(robot daemon)`` holds (bounded), then (``kill_servo``)
    until the daemon has taken the fault; the robot daemon's status then."""
    hd = HumanDaemon(load_human_config(human))
    ht = asyncio.create_task(hd.run())
    await asyncio.wait_for(hd.ready.wait(), 20)
    rd = RobotDaemon(load_robot_config(robot))
    rt = asyncio.create_task(rd.run())
    await asyncio.wait_for(rd.ready.wait(), 60)
    await async_wait_until(lambda: until(rd), what="the scenario's condition")
    if kill_servo:
        rd.servo.process.kill()
        await async_wait_until(lambda: rd.status()["fault"], what="the servo fault")
    status = rd.status()
    status["decision_count"] = len(rd.state.decisions)
    status["results"] = len(rd.servo.results)
    rd.stop()
    await asyncio.wait_for(rt, 30)
    hd.stop()
    await asyncio.wait_for(ht, 30)
    return status


@pytest.mark.slow
def test_frames_flow_through_validation_intent_and_the_servo_process(tmp_path: Path) -> None:
    human, robot = setup(tmp_path, threshold=0.01)  # any non-stand class fires: plumbing only

    def done(rd: RobotDaemon) -> bool:
        st = rd.status()
        return bool(
            st["frames"] > 150 and rd.state.decisions and rd.servo.results and st["servo"]
        )

    st = asyncio.run(asyncio.wait_for(_run_pair(human, robot, done), 120))
    assert st["frames"] > 150
    assert st["steps"] == st["frames"]
    assert not st["fault"]
    assert st["rtt_ns"] is not None and st["rtt_ns"] > 0
    assert st["decision_count"] >= 1
    assert st["results"] >= 1  # a response ran on the sim arm and finished
    assert st["servo"]  # the servo process reports its statistics


@pytest.mark.slow
def test_a_dead_servo_process_faults_the_daemon(tmp_path: Path) -> None:
    human, robot = setup(tmp_path, threshold=0.99)
    st = asyncio.run(
        asyncio.wait_for(
            _run_pair(human, robot, lambda rd: rd.status()["frames"] > 0, kill_servo=True), 120
        )
    )
    assert st["fault"]
    assert not st["running"]


def test_config_errors_name_the_file_and_key(tmp_path: Path) -> None:
    import pytest  # noqa: PLC0415

    from hrc.errors import ConfigError  # noqa: PLC0415

    bad = tmp_path / "robot.toml"
    bad.write_text('[intent]\nmodel = "missing.onnx"\n')
    with pytest.raises(ConfigError, match=r"robot.toml: intent.model: .*does not exist"):
        load_robot_config(bad)
    bad.write_text('[intent]\nmodel = "m.onnx"\nthreshold = 1.5\n')
    with pytest.raises(ConfigError, match="threshold"):
        load_robot_config(bad)
