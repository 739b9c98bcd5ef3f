"""An xArm controller emulator that the unmodified xarm-python-sdk drives.

``hrc.xarm.wire`` (control framing, replies, report packets) and
``hrc.xarm.controller`` (the controller model) are sans-IO; ``hrc.xarm.emulator``
serves them over TCP; ``hrc.xarm.sdk_ports`` points the SDK at the emulator;
``hrc.xarm.record`` writes and reads the command recording. See
docs/xarm-emulator.md.
"""

from __future__ import annotations

from hrc.xarm.controller import (
    C23_JOINT_LIMIT,
    C24_SPEED_LIMIT,
    CommandRecord,
    ControllerConfig,
    Mode,
    State,
    XArmController,
)
from hrc.xarm.emulator import EmulatorConfig, EmulatorThread, XArmEmulator
from hrc.xarm.sdk_ports import XArmPorts, assert_no_uds, point_sdk_at, sdk_pointed_at, uds_files

__all__ = [
    "C23_JOINT_LIMIT",
    "C24_SPEED_LIMIT",
    "CommandRecord",
    "ControllerConfig",
    "EmulatorConfig",
    "EmulatorThread",
    "Mode",
    "State",
    "XArmController",
    "XArmEmulator",
    "XArmPorts",
    "assert_no_uds",
    "point_sdk_at",
    "sdk_pointed_at",
    "uds_files",
]
