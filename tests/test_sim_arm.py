"""The kinematic xArm 6: latest wins, faults like the controller, records commands."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from hrc.robot.arm.sim import C23_JOINT_LIMIT, C24_SPEED_LIMIT, SimArm


def test_latest_command_wins_and_is_recorded():
    arm = SimArm()
    arm.connect()
    arm.servo_j([0.001] * 6)
    arm.servo_j([0.002] * 6)
    arm.set_gripper(400.0)
    q = arm.joints()
    assert q.shape == (7,)
    assert np.allclose(q, [0.002] * 6 + [400.0])
    assert [c.kind for c in arm.commands] == ["servo", "servo", "gripper"]
    assert arm.commands[0].t_ns <= arm.commands[1].t_ns
    assert arm.error_code == 0


def test_joint_limit_raises_c23_and_freezes():
    arm = SimArm()
    arm.servo_j([0, 0, 0.5, 0, 0, 0])  # J3 upper limit is 0.19198
    assert arm.error_code == C23_JOINT_LIMIT
    arm.servo_j([0.001] * 6)
    assert np.allclose(arm.joints()[:6], 0.0)
    assert not arm.commands[-1].accepted
    assert arm.errors[0].code == C23_JOINT_LIMIT
    arm.clean_error()
    arm.servo_j([0.001] * 6)
    assert arm.error_code == 0


def test_speed_over_limit_raises_c24():
    arm = SimArm()
    step = math.radians(180) * 0.004 * 1.2
    arm.servo_j([step, 0, 0, 0, 0, 0])
    assert arm.error_code == C24_SPEED_LIMIT


def test_nan_command_is_an_error():
    arm = SimArm()
    arm.servo_j([math.nan] * 6)
    assert arm.error_code != 0


def test_latency_and_round_trip():
    arm = SimArm(latency_ns=2_000_000)
    rtt = arm.servo_j([0.0] * 6)
    assert rtt >= 2_000_000


def test_save_npz(tmp_path: Path):
    arm = SimArm(q0=[0.0] * 6)
    for i in range(5):
        arm.servo_j([0.001 * i] * 6)
    arm.set_gripper(10.0)
    p = tmp_path / "cmds.npz"
    arm.save_npz(p)
    with np.load(p) as d:
        assert d["servo_q"].shape == (5, 6)
        assert d["servo_t_ns"].shape == (5,)
        assert d["servo_ok"].all()
        assert d["gripper_pos"].tolist() == [10.0]


def test_the_record_can_be_bounded():
    arm = SimArm(max_records=3)
    for k in range(10):
        arm.servo_j([0.001 * k] * 6)
    assert len(arm.commands) == 3 and arm.commands[-1].values[0] == pytest.approx(0.009)
