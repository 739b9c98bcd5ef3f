"""The ``xarm`` backend: a UFactory xArm 6 through xarm-python-sdk in servo mode.

Servo mode executes the latest ``set_servo_angle_j`` at full speed, so the
servo loop's per-tick limits are the only speed limit: the backend never
sends anything the loop did not limit. Every SDK call goes through one lock
inside the SDK; the gripper (RS485 pass-through, several round trips) is sent
only when the loop asks, which it does on change and at a bounded rate.

Failures are faults, not exceptions, on the servo path: a non-zero SDK code
stops the trajectory (the loop checks ``error_code`` after every command) and
is kept with the controller's error code, or a negative code for failures of
the connection itself (``SDK_CODES``).
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Final

import numpy as np
import numpy.typing as npt

from hrc.errors import TransportError
from hrc.robot.arm.base import Arm, ArmFault
from hrc.robot.servo.limits import N_JOINTS
from hrc.xarm.sdk_ports import XArmPorts, point_sdk_at, uds_files

log = logging.getLogger("hrc.robot.xarm")

#: SDK return codes that are not controller errors (xarm.x3.code.APIState and
#: XCONF.UxbusState); reported as negative codes so they never read as a C-code.
SDK_CODES: Final[dict[int, str]] = {
    -1: "not connected",
    -2: "not ready (not enabled, or state not set)",
    -8: "joint command out of range",
    3: "reply timeout",
    4: "reply length error",
    5: "reply sequence error",
    6: "protocol flag error",
    7: "reply function mismatch",
    8: "send failed",
    9: "state not ready to move",
    10: "invalid result",
    11: "other error",
    12: "parameter error",
}
HAS_ERROR: Final = 1  # the controller is in its error state: see error_code
HAS_WARN: Final = 2  # a warning is pending: the command still ran
SERVO_MODE: Final = 1
MANUAL_MODE: Final = 2  # teach mode: the arm is moved by hand
READY_STATES: Final = (0, 1, 2)  # ready, moving, sleeping (mode/state in the report)


@dataclass(frozen=True)
class XArmSettings:
    """Where the controller is and how to drive it (``[arm]`` in robot.toml)."""

    host: str = "192.168.1.185"
    #: None = the SDK's ports (502 control, 30001-30003 reports).
    ports: XArmPorts | None = None
    gripper: bool = True
    #: Gripper speed (the SDK's r/min units).
    gripper_speed: float = 5000.0
    #: How long to wait for the controller to report servo mode after connecting.
    ready_timeout_s: float = 3.0


class XArm(Arm):
    """xArm 6 in servo mode through the unmodified SDK (``XArmAPI``)."""

    def __init__(
        self,
        settings: XArmSettings,
        *,
        clock: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        self.settings = settings
        self._clock = clock
        self._api: Any = None
        self._code = 0
        self._errors: list[ArmFault] = []
        self._lock = threading.Lock()  # the SDK's callbacks run on its report thread
        self._gripper_pos = 0.0
        self._mode = SERVO_MODE

    # -- life cycle ----------------------------------------------------------------

    def connect(self) -> None:
        """Connect, clear warnings, enable, servo mode, ready; refuse a controller
        that is in its error state (``recover`` is an explicit step)."""
        self._open()
        self._enter_mode(SERVO_MODE)
        if self.settings.gripper:
            api = self._api
            self._check("set_gripper_mode", api.set_gripper_mode(0))
            self._check("set_gripper_enable", api.set_gripper_enable(True))
            self._check("set_gripper_speed", api.set_gripper_speed(self.settings.gripper_speed))
            self._read_gripper()
        log.info("xArm at %s: servo mode, version %s", self.settings.host, self._api.version)

    def connect_manual(self) -> None:
        """Connect in manual (teach) mode for recording: the arm is moved by hand
        and only read; no motion command is ever sent."""
        self._open()
        self._enter_mode(MANUAL_MODE)
        if self.settings.gripper:
            self._read_gripper()

    def _read_gripper(self) -> None:
        code, pos = self._api.get_gripper_position()
        if code == 0 and pos is not None:
            self._gripper_pos = float(pos)

    def _open(self) -> None:
        if self.settings.ports is not None:
            point_sdk_at(self.settings.ports)  # refuses while a UDS redirect file exists
        elif uds_files():
            # On the controller box itself this is the SDK's intended shortcut.
            log.warning("the SDK will connect through %s, not TCP", uds_files()[0])
        from xarm.wrapper import XArmAPI  # noqa: PLC0415 (heavy; only for this backend)

        try:
            self._api = XArmAPI(self.settings.host, is_radian=True)
        except Exception as exc:  # the SDK raises bare Exception
            raise TransportError(f"xArm at {self.settings.host}: {exc}") from exc
        api = self._api
        if not api.connected:
            raise TransportError(f"xArm at {self.settings.host}: not connected")
        api.register_error_warn_changed_callback(self._on_error_warn)
        api.register_connect_changed_callback(self._on_connect_changed)
        if api.error_code:
            code = int(api.error_code)
            self.close()
            raise TransportError(
                f"xArm at {self.settings.host} is in error C{code}: "
                "clear it first (xArm Studio, or the SDK's clean_error)"
            )

    def _enter_mode(self, mode: int) -> None:
        api = self._api
        api.clean_warn()
        self._check("motion_enable", api.motion_enable(True))
        self._check("set_mode", api.set_mode(mode))
        self._check("set_state", api.set_state(0))
        self._mode = mode
        # Mode and state come only from the report stream: wait until it agrees.
        end = time.monotonic() + self.settings.ready_timeout_s
        while time.monotonic() < end:
            if api.mode == mode and api.state in READY_STATES and not api.error_code:
                return
            time.sleep(0.01)
        raise TransportError(
            f"xArm at {self.settings.host}: not in mode {mode} after "
            f"{self.settings.ready_timeout_s} s (mode {api.mode}, state {api.state}, "
            f"error {api.error_code})"
        )

    def _check(self, what: str, code: int) -> None:
        if code not in (0, HAS_WARN):
            raise TransportError(f"xArm {what}: {self._describe(int(code))}")

    def _describe(self, code: int) -> str:
        if code == HAS_ERROR and self._api is not None:
            return f"controller error C{self._api.error_code}"
        return f"code {code} ({SDK_CODES.get(code, 'unknown')})"

    def recover(self) -> None:
        """The documented sequence: clean error and warning, enable, servo mode, ready."""
        if self._api is None or not self._api.connected:
            raise TransportError(f"xArm at {self.settings.host}: not connected")
        self._check("clean_error", self._api.clean_error())
        self._enter_mode(self._mode)
        with self._lock:
            self._code = 0

    def stop(self) -> None:
        """Stop motion now (state 4); servo mode needs ``recover`` afterwards."""
        if self._api is not None and self._api.connected:
            with contextlib.suppress(Exception):
                self._api.set_state(4)

    def close(self) -> None:
        if self._api is not None:
            with contextlib.suppress(Exception):
                self._api.release_error_warn_changed_callback(self._on_error_warn)
                self._api.release_connect_changed_callback(self._on_connect_changed)
            with contextlib.suppress(Exception):
                self._api.disconnect()
            self._api = None

    # -- the servo path ------------------------------------------------------------

    def servo_j(self, q: Sequence[float] | npt.NDArray[np.float64]) -> int:
        start = self._clock()
        if self._code != 0:
            return 0  # faulted: send nothing until recovered
        code = self._api.set_servo_angle_j([float(x) for x in q[:N_JOINTS]], is_radian=True)
        rtt = self._clock() - start
        if code not in (0, HAS_WARN):
            self._fault_from(int(code), start, "set_servo_angle_j")
        return rtt

    def set_gripper(self, pos: float) -> None:
        if not self.settings.gripper or self._code != 0:
            return
        t = self._clock()
        code = self._api.set_gripper_position(float(pos), wait=False)
        if code in (0, HAS_WARN):
            self._gripper_pos = float(pos)
        else:
            self._fault_from(int(code), t, "set_gripper_position")

    def joints(self) -> npt.NDArray[np.float64]:
        code, angles = self._api.get_servo_angle(is_radian=True)
        if code != 0 or angles is None or len(angles) < N_JOINTS:
            raise TransportError(f"xArm get_servo_angle: {self._describe(int(code))}")
        q = [float(a) for a in angles[:N_JOINTS]]
        if not all(math.isfinite(a) for a in q):
            raise TransportError(f"xArm get_servo_angle: non-finite joints {q}")
        return np.array([*q, self._gripper_pos], dtype=np.float64)

    def _controller_error(self) -> int:
        """The controller's error code now: the report stream may not have said yet."""
        if self._api is None:
            return 0
        with contextlib.suppress(Exception):
            code, codes = self._api.get_err_warn_code()
            if code == 0 and codes and codes[0]:
                return int(codes[0])
        return int(self._api.error_code or 0)

    def _fault_from(self, code: int, t_ns: int, what: str) -> None:
        if code == HAS_ERROR:
            c = self._controller_error()
            self._fault(t_ns, c or HAS_ERROR, f"{what}: controller error C{c}")
        else:
            self._fault(t_ns, -abs(code), f"{what}: {self._describe(code)}")

    def _fault(self, t_ns: int, code: int, message: str) -> None:
        with self._lock:
            if self._code == 0:
                self._code = code
            self._errors.append(ArmFault(t_ns, code, message))
        log.error("xArm fault %s", message)

    # -- SDK callbacks (its report thread) -----------------------------------------

    def _on_error_warn(self, data: dict[str, Any]) -> None:
        code = int(data.get("error_code", 0) or 0)
        if code:
            self._fault(self._clock(), code, f"controller error C{code}")
        warn = int(data.get("warn_code", 0) or 0)
        if warn:
            log.warning("xArm warning W%d", warn)

    def _on_connect_changed(self, data: dict[str, Any]) -> None:
        if not data.get("connected", True) or not data.get("reported", True):
            self._fault(self._clock(), -1, "connection to the controller lost")

    # -- state ---------------------------------------------------------------------

    @property
    def error_code(self) -> int:
        return self._code

    @property
    def errors(self) -> list[ArmFault]:
        with self._lock:
            return list(self._errors)
