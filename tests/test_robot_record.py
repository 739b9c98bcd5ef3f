"""hrc-robot record: a demonstration from the live human daemon and an arm's joints,
on one clock, written in the demonstration format and read back."""

from __future__ import annotations

import asyncio
from pathlib import Path

import numpy as np
import pytest
from conftest import free_port

from hrc.cli.robot import main
from hrc.demos.format import read_demo, write_demo
from hrc.human.config import load_human_config
from hrc.human.daemon import HumanDaemon
from hrc.robot.config import RobotNetworkConfig
from hrc.robot.record import DemoRecorder, ScriptedMotion

REPO = Path(__file__).resolve().parents[1]




def motion() -> np.ndarray:
    u = np.linspace(0.0, 1.0, 250)[:, None]
    return np.hstack([0.3 * u * np.ones((1, 6)), 800.0 * u])


async def _record(tmp: Path, seconds: float) -> DemoRecorder:
    port = free_port()
    cfg = tmp / "human.toml"
    cfg.write_text(
        (REPO / "daemons" / "human-sim.toml")
        .read_text()
        .replace("bind_port = 47700", f"bind_port = {port}")
    )
    hd = HumanDaemon(load_human_config(cfg))
    ht = asyncio.create_task(hd.run())
    await asyncio.wait_for(hd.ready.wait(), 20)
    arm = ScriptedMotion(motion(), delay_s=0.5)
    rec = DemoRecorder(RobotNetworkConfig(human_port=port), arm, "wave")
    try:
        demo = await rec.run(seconds)
    finally:
        hd.stop()
        await asyncio.wait_for(ht, 30)
    rec.demo = demo  # type: ignore[attr-defined]
    return rec


@pytest.mark.slow
def test_records_frames_and_joints_on_one_clock(tmp_path: Path) -> None:
    rec = asyncio.run(asyncio.wait_for(_record(tmp_path, 3.0), 60))
    demo = rec.demo  # type: ignore[attr-defined]
    assert 60 < demo.meta.human_rate_hz < 110  # the glove's ~87 Hz, every FRAME kept
    assert 200 < demo.meta.robot_rate_hz <= 251  # joints on the 250 Hz grid (stalls skip)
    assert len(demo.human_t_s) > 150 and len(demo.robot_t_s) > 500
    # One clock: both streams cover the same span of this host's monotonic time.
    assert abs(demo.human_t_s[0] - demo.robot_t_s[0]) < 0.5
    assert abs(demo.human_t_s[-1] - demo.robot_t_s[-1]) < 0.2
    assert np.all(np.diff(demo.robot_t_s) > 0)
    # The scripted arm held, moved after its delay, and ended at its last row.
    q = demo.robot_q
    assert np.allclose(q[0], motion()[0]) and np.allclose(q[-1], motion()[-1])
    onset = demo.robot_t_s[np.argmax(q[:, 0] > 0)] - demo.robot_t_s[0]
    assert 0.4 < onset < 0.8
    assert demo.labels is None and demo.meta.gesture == "wave"
    back = read_demo(write_demo(tmp_path / "wave_000", demo))
    assert np.array_equal(back.human, demo.human) and np.array_equal(back.robot_q, demo.robot_q)


def test_no_human_daemon_is_a_clear_error(tmp_path: Path) -> None:
    rec = DemoRecorder(RobotNetworkConfig(human_port=free_port()), ScriptedMotion(motion()), "wave")
    with pytest.raises(Exception, match="no demonstration: 0 FRAMEs"):
        asyncio.run(rec.run(0.3))


def test_cli_refuses_without_a_script_or_over_a_demo(tmp_path: Path, capsys) -> None:
    out = str(tmp_path / "d")
    assert main(["record", "--gesture", "wave", "--out", out, "--seconds", "1"]) == 2
    assert "--script" in capsys.readouterr().err
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "human.csv").write_text("x")
    assert main(["record", "--gesture", "wave", "--out", str(tmp_path / "d")]) == 2
    assert "never overwritten" in capsys.readouterr().err


def test_scripted_motion_rejects_bad_rows() -> None:
    with pytest.raises(ValueError, match=r"\(N, 7\)"):
        ScriptedMotion(np.zeros((3, 6)))
    with pytest.raises(ValueError, match="finite"):
        ScriptedMotion(np.full((3, 7), np.nan))
