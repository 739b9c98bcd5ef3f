"""The arm named by ``[arm]`` in robot.toml, as a factory the servo process calls.

The factory crosses into the spawned servo process, so it is a picklable
``functools.partial`` of a module-level class, never a closure.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

from hrc.robot.arm.base import Arm
from hrc.robot.arm.sim import SimArm
from hrc.robot.arm.xarm import XArm, XArmSettings
from hrc.robot.config import ArmConfig, SimArmConfig
from hrc.xarm.sdk_ports import XArmPorts

SIM_RECORDS = 10_000  # ~40 s of commands


def arm_factory(cfg: ArmConfig) -> Callable[[], Arm]:
    if isinstance(cfg, SimArmConfig):
        # In the servo process nobody reads the record: keep it bounded.
        return functools.partial(SimArm, max_records=SIM_RECORDS)
    ports = None
    if any((cfg.control_port, cfg.report_port, cfg.report_real_port, cfg.report_normal_port)):
        std = XArmPorts()
        ports = XArmPorts(
            control=cfg.control_port or std.control,
            normal=cfg.report_normal_port or std.normal,
            rich=cfg.report_port or std.rich,
            real=cfg.report_real_port or std.real,
        )
    settings = XArmSettings(
        host=cfg.host,
        ports=ports,
        gripper=cfg.gripper,
        gripper_speed=cfg.gripper_speed,
        ready_timeout_s=cfg.ready_timeout_s,
    )
    return functools.partial(XArm, settings)
