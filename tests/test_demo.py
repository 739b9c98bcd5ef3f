"""The main job (`make demo` = `hrc-robot demo`): the whole system emulated on this
machine, real code paths (pty glove, UDP, onnxruntime, servo process, the unmodified
xArm SDK against the controller emulator in its own process)."""

from __future__ import annotations

import asyncio

import pytest

from hrc.demo import demo_schedule, run_demo
from hrc.xarm.sdk_ports import uds_files


@pytest.mark.slow
def test_the_demo_passes_each_gesture_once_and_nothing_else_moves() -> None:
    assert not uds_files()
    lines: list[str] = []
    result = asyncio.run(asyncio.wait_for(run_demo(lines.append), 180))
    assert result.ok, (result.problems, lines)
    assert [g for g, _, _ in result.decisions] == ["wave", "grab"]
    assert all(ok for _, ok, _ in result.responses)
    assert result.servo_commands > 1000 and result.commands_outside == 0
    assert result.frames > 20 * 80  # ~87 Hz for the whole schedule
    assert any("recognised wave" in line for line in lines)
    assert not uds_files()


def test_the_schedule_leaves_each_response_time_to_finish() -> None:
    s = demo_schedule()
    assert [seg.gesture for seg in s.segments] == ["stand", "wave", "stand", "grab", "stand"]
    assert all(seg.duration_s >= 6 for seg in s.segments[2::2])
