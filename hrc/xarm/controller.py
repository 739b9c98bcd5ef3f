"""A model of the xArm 6 controller, sans-IO: decoded requests in, replies out.

Time is explicit (``now_ns``, monotonic nanoseconds), so the model is tested
without sockets or sleeps and the emulator drives it from its event loop.

What it models (the parts of a real controller that the SDK and our servo
backend depend on):

* mode (0 position, 1 servo, ...) and state (1 moving, 2 sleeping/ready,
  3 paused, 4 stopped): a mode change or a motor enable leaves the arm stopped
  (not ready) until ``set_state(0)``;
* servo mode executes the latest ``set_servo_angle_j`` target (latest wins, no
  queue), checked against the joint limits (C23) and a joint-speed limit (C24):
  the step from the previous target over the time since it, judged over at least
  one controller cycle and at most ``step_window_s``;
* an error stops the arm and disables the motors; it needs ``clean_error``, then
  ``motion_enable(True)``, ``set_mode``, ``set_state(0)``;
* the xArm gripper behind the RS485 pass-through the SDK uses (Modbus RTU
  function codes 0x03/0x10 to slave 8, and the older register commands);
* optional reply latency and jitter, and a recorder of every command.
"""

from __future__ import annotations

import logging
import math
import random
import struct
from collections import Counter
from dataclasses import dataclass, field
from enum import IntEnum

import hrc.xarm.wire as wire  # noqa: PLR0402 - not via the package (a layer above)
from hrc.errors import ConfigError, DecodeError
from hrc.xarm.wire import ReportKind, ReportState, Request

log = logging.getLogger(__name__)

TAU = 2.0 * math.pi
# xArm 6 joint ranges, rad (the same numbers as hrc/robot/servo/limits.py; copied
# so that the emulator stays independent of the robot daemon).
XARM6_LOWER: tuple[float, ...] = (-TAU, -2.059, -3.927, -TAU, -1.69297, -TAU)
XARM6_UPPER: tuple[float, ...] = (TAU, 2.0944, 0.19198, TAU, math.pi, TAU)
N_JOINTS = 6
N_SLOTS = 7  # the protocol always carries 7 joint values

# Controller error codes (xArm user manual, "C" codes).
C23_JOINT_LIMIT = 23
C24_SPEED_LIMIT = 24

VERSION = "6,6,XI1304000000,AC1303000000,v2.5.0"  # axis,type,robotSN,boxSN,version
VERSION_REPLY_LEN = 40

# Gripper: xArm Gripper registers (xarm/core/config/x_config.py ServoConf).
GRIPPER_ID = 8
RS485_HOST_ID = 9
REG_STATUS = 0x0000
REG_ERR_CODE = 0x000F
REG_CON_EN = 0x0100
REG_CON_MODE = 0x0101
REG_RESET_ERR = 0x0109
REG_POS_SPD = 0x0303
REG_TARGET_POS = 0x0700
REG_CURR_POS = 0x0702
REG_VERSION = 0x0801  # .. 0x0803
REG_MT_ZERO = 0x0817
REG_TGPIO_BAUD = 0x0A0B  # read address of the tool RS485 baud-rate index
REG_TGPIO_BAUD_WRITE = 0x1A0B
BAUD_2M_INDEX = 11  # index of 2000000 in the SDK's BAUDRATES
GRIPPER_MIN, GRIPPER_MAX = -10, 850  # pulses
GRIPPER_VERSION = (3, 4, 3)
MODBUS_MAX_READ = 125  # registers in one Modbus read reply


class Mode(IntEnum):
    POSITION = 0
    SERVO = 1
    TEACH = 2


class State(IntEnum):
    MOVING = 1
    SLEEPING = 2
    PAUSED = 3
    STOPPED = 4


class Code(IntEnum):
    """The function codes this model understands (xarm XCONF.UxbusReg)."""

    GET_VERSION = 1
    GET_ROBOT_SN = 2
    SYSTEM_CONTROL = 10
    MOTION_EN = 11
    SET_STATE = 12
    GET_STATE = 13
    GET_CMDNUM = 14
    GET_ERROR = 15
    CLEAN_ERR = 16
    CLEAN_WAR = 17
    SET_MODE = 19
    MOVE_SERVOJ = 29
    GET_TCP_POSE = 41
    GET_JOINT_POS = 42
    RS485_RTU = 124
    TGPIO_ERR = 125
    TGPIO_W16B = 127
    TGPIO_R16B = 128
    TGPIO_W32B = 129
    TGPIO_R32B = 130


# Getters we answer with zeros of the size the SDK reads (so nothing hangs or
# index-errors); setters not listed are acknowledged and recorded.
ZERO_REPLY_SIZES: dict[int, int] = {
    3: 1,  # check_verification
    5: 1,  # get_report_tau_or_i
    7: 1,  # get_allow_approx_motion
    43: 28,  # get_ik
    44: 24,  # get_fk
    45: 1,  # is_joint_limit
    46: 1,  # is_tcp_limit
    49: 1,  # get_reduced_mode
    53: 21,  # get_reduced_states
    55: 28,  # get_joint_tau
    57: 1,  # get_safe_level
    65: 1,  # get_traj_rw_status
    67: 112,  # get_dh_params
    69: 1,  # get_movement
    91: 24,  # get_position_aa
    131: 2,  # cgpio_get_auxdigit
    132: 2,
    133: 2,
    140: 6,  # get_power_board_version
    141: 2,  # get_hd_types
    200: 24,  # ft_sensor_get_data
    203: 1,  # ft_sensor_app_get
}
# Setters a real controller accepts that do not change what we model.
ACK_CODES = frozenset(
    {
        4,
        10,
        18,
        31,
        32,
        33,
        34,
        35,
        36,
        37,
        38,
        39,
        40,
        47,
        48,
        50,
        51,
        52,
        56,
        58,
        59,
        60,
        66,
        70,
        73,
        77,
        78,
        79,
        80,
        123,
        240,
        253,
        254,
    }
)

CODE_NAMES: dict[int, str] = {c.value: c.name.lower() for c in Code}

# What one dispatched command gives: reply payload, outcome, decoded values, implied speed.
_Result = tuple[bytes, str, tuple[float, ...], float]


@dataclass(frozen=True)
class ControllerConfig:
    """Limits and timing of the emulated controller."""

    lower: tuple[float, ...] = XARM6_LOWER
    upper: tuple[float, ...] = XARM6_UPPER
    speed_limit: float = math.pi  # rad/s (180 deg/s)
    # One controller servo cycle: a step is never judged over less than this.
    cycle_s: float = 0.004
    # A step after a pause is judged over at most this long (the controller
    # executes a servo target within a few cycles, it does not ramp to it).
    step_window_s: float = 0.1
    latency_s: float = 0.0  # added to every reply
    jitter_s: float = 0.0  # uniform extra delay in [0, jitter_s]
    initial_angles: tuple[float, ...] = (0.0,) * N_JOINTS
    gripper_pulses_per_rpm_s: float = 0.5  # gripper pulses/s per r/min of speed register
    gripper_default_speed: int = 1500  # r/min until the SDK sets one
    version: str = VERSION
    seed: int | None = None

    def __post_init__(self) -> None:
        if len(self.lower) != N_JOINTS or len(self.upper) != N_JOINTS:
            raise ConfigError(f"joint limits need {N_JOINTS} values each")
        if any(not lo < hi for lo, hi in zip(self.lower, self.upper, strict=True)):
            raise ConfigError("every lower joint limit must be below its upper limit")
        if not (self.speed_limit > 0 and self.cycle_s > 0 and self.step_window_s >= self.cycle_s):
            raise ConfigError("speed_limit and cycle_s must be > 0, step_window_s >= cycle_s")
        if self.latency_s < 0 or self.jitter_s < 0:
            raise ConfigError("latency and jitter must be >= 0")
        if len(self.initial_angles) != N_JOINTS:
            raise ConfigError(f"initial_angles needs {N_JOINTS} values")
        if len(self.version.encode()) >= VERSION_REPLY_LEN:
            raise ConfigError(f"version text must be under {VERSION_REPLY_LEN} bytes")


@dataclass(frozen=True)
class CommandRecord:
    """One received command: arrival time, function code, decoded values, outcome.

    ``values`` for ``move_servoj`` (29) are the 7 joint targets (rad), speed
    (rad/s), acceleration (rad/s²) and time (s) as sent (float32); for other
    commands the decoded integers/floats of the payload. ``implied_speed`` is the
    largest joint speed (rad/s) the servo step implies (NaN for other commands).
    """

    t_ns: int
    trans_id: int
    code: int
    name: str
    outcome: str
    values: tuple[float, ...] = ()
    implied_speed: float = math.nan


@dataclass
class Gripper:
    """xArm Gripper: enable, speed, target; position moves toward the target."""

    enabled: bool = False
    mode: int = 0
    speed: int = 0
    target: int = 850
    position: float = 850.0
    error: int = 0
    t_ns: int = 0

    def advance(self, now_ns: int, pulses_per_rpm_s: float, default_speed: int) -> None:
        dt = max(0, now_ns - self.t_ns) / 1e9
        self.t_ns = max(self.t_ns, now_ns)
        if not self.enabled or dt == 0:
            return
        step = (self.speed or default_speed) * pulses_per_rpm_s * dt
        delta = self.target - self.position
        self.position = (
            float(self.target) if abs(delta) <= step else self.position + math.copysign(step, delta)
        )


@dataclass
class XArmController:
    """The controller state machine; see the module docstring."""

    config: ControllerConfig = field(default_factory=ControllerConfig)
    mode: Mode = Mode.POSITION
    state: State = State.STOPPED
    error_code: int = 0
    warn_code: int = 0
    motors_enabled: bool = False
    records: list[CommandRecord] = field(default_factory=list)
    unknown_codes: Counter[int] = field(default_factory=Counter)
    record_commands: bool = True

    def __post_init__(self) -> None:
        self.angles: list[float] = [*self.config.initial_angles, 0.0]
        self.joint_speeds: list[float] = [0.0] * N_SLOTS
        self.last_target_ns: int | None = None
        self.gripper = Gripper()
        self.tgpio_baud_index = BAUD_2M_INDEX
        self.report_count = 0
        self._rng = random.Random(self.config.seed)

    # --- public API used by the emulator and by tests ------------------------

    @property
    def ready(self) -> bool:
        return self.state not in (State.STOPPED,) and self.error_code == 0

    def status_byte(self) -> int:
        s = 0
        if not self.ready:
            s |= wire.STATUS_NOT_READY
        if self.error_code:
            s |= wire.STATUS_ERROR
        if self.warn_code:
            s |= wire.STATUS_WARN
        return s

    def inject_error(self, code: int) -> None:
        """Put the controller into the error state with ``code`` (1..255)."""
        if not 0 < code < 256:
            raise ValueError("an error code is 1..255")
        self._fault(code)

    def inject_warning(self, code: int) -> None:
        if not 0 < code < 256:
            raise ValueError("a warning code is 1..255")
        self.warn_code = code

    def reply_delay_s(self) -> float:
        """How long the emulator waits before sending the next reply."""
        jitter = self._rng.uniform(0.0, self.config.jitter_s) if self.config.jitter_s else 0.0
        return self.config.latency_s + jitter

    def handle(self, req: Request, now_ns: int) -> bytes:
        """Execute one request received at ``now_ns``; return the reply bytes."""
        if req.protocol == wire.PROTOCOL_STANDARD:
            self._record(req, now_ns, "unsupported_modbus", tuple(req.payload[:1]))
            return wire.encode_modbus_exception(req, 0x01)
        if req.protocol == wire.PROTOCOL_HEARTBEAT:
            return wire.encode_reply(req, self.status_byte())
        try:
            payload, outcome, values, speed = self._dispatch(req, now_ns)
        except DecodeError as exc:
            # A known code with a payload too short to decode: answer "invalid".
            self._record(req, now_ns, f"bad_payload:{exc.reason}", ())
            return wire.encode_reply(req, self.status_byte() | wire.STATUS_INVALID)
        self._record(req, now_ns, outcome, values, speed)
        return wire.encode_reply(req, self.status_byte(), payload)

    def report_state(self, now_ns: int) -> ReportState:
        self.gripper.advance(
            now_ns, self.config.gripper_pulses_per_rpm_s, self.config.gripper_default_speed
        )
        moving = self._servo_active(now_ns)
        speeds = tuple(self.joint_speeds) if moving else (0.0,) * N_SLOTS
        mask = (1 << N_JOINTS) - 1 if self.motors_enabled else 0
        return ReportState(
            state=int(State.MOVING if self.ready and moving else self.state),
            mode=int(self.mode),
            angles=tuple(self.angles),
            mtbrake=mask,
            mtable=mask,
            error_code=self.error_code,
            warn_code=self.warn_code,
            joint_limits=(20.0, 0.01, 20.0, 0.0001, self.config.speed_limit),
            joint_speeds=speeds,
            count=self.report_count,
        )

    def report(self, kind: ReportKind, now_ns: int) -> bytes:
        return wire.encode_report(kind, self.report_state(now_ns))

    # --- internals -----------------------------------------------------------

    def _servo_active(self, now_ns: int) -> bool:
        t = self.last_target_ns
        return t is not None and now_ns - t < self.config.step_window_s * 1e9

    def _record(
        self,
        req: Request,
        now_ns: int,
        outcome: str,
        values: tuple[float, ...],
        speed: float = math.nan,
    ) -> None:
        if self.record_commands:
            name = CODE_NAMES.get(req.code, f"code_{req.code}")
            self.records.append(
                CommandRecord(now_ns, req.trans_id, req.code, name, outcome, values, speed)
            )

    def _fault(self, code: int) -> None:
        self.error_code = code
        self.state = State.STOPPED
        self.motors_enabled = False
        self.last_target_ns = None
        self.joint_speeds = [0.0] * N_SLOTS

    def _dispatch(self, req: Request, now_ns: int) -> _Result:
        code, p = req.code, req.payload
        nan = math.nan
        if code == Code.GET_VERSION:
            text = self.config.version.encode()
            return text + bytes(VERSION_REPLY_LEN - len(text)), "ok", (), nan
        if code == Code.GET_ROBOT_SN:
            sn = self.config.version.split(",")[2].encode() + b"\0"
            return (sn + bytes(VERSION_REPLY_LEN))[:VERSION_REPLY_LEN], "ok", (), nan
        if code == Code.MOTION_EN:
            axis, enable = _u8s(p, 2)
            return b"", self._motion_enable(axis, bool(enable)), (axis, enable), nan
        if code == Code.SET_STATE:
            (value,) = _u8s(p, 1)
            return b"", self._set_state(value), (value,), nan
        if code == Code.GET_STATE:
            st = State.MOVING if self.ready and self._servo_active(now_ns) else self.state
            return bytes([int(st)]), "ok", (), nan
        if code == Code.GET_CMDNUM:
            return struct.pack(">H", 0), "ok", (), nan
        if code == Code.GET_ERROR:
            return bytes([self.error_code, self.warn_code]), "ok", (), nan
        if code == Code.CLEAN_ERR:
            self.error_code = 0
            return b"", "ok", (), nan
        if code == Code.CLEAN_WAR:
            self.warn_code = 0
            return b"", "ok", (), nan
        if code == Code.SET_MODE:
            (mode,) = _u8s(p, 1)
            return b"", self._set_mode(mode), tuple(p), nan
        if code == Code.MOVE_SERVOJ:
            servo = wire.f32_values(p, 0, 10)
            outcome, speed = self._servo(servo[:N_SLOTS], now_ns)
            return b"", outcome, servo, speed
        if code == Code.GET_JOINT_POS:
            if p and p[0] & 0x0F > 1:  # get_joint_states(num): positions, velocities, efforts
                n = p[0] & 0x0F
                blocks = [self.angles, self.joint_speeds] + [[0.0] * N_SLOTS] * (n - 2)
                return b"".join(wire.pack_f32(b) for b in blocks[:n]), "ok", (float(n),), nan
            return wire.pack_f32(self.angles), "ok", (), nan
        if code == Code.GET_TCP_POSE:
            return wire.pack_f32([0.0] * 6), "ok", (), nan
        if code in (Code.TGPIO_R16B, Code.TGPIO_R32B):
            bid, addr = _bid_addr(p)
            value = self._read_register(bid, addr, now_ns)
            return struct.pack(">i", value), "ok", (bid, addr), nan
        if code in (Code.TGPIO_W16B, Code.TGPIO_W32B):
            bid, addr = _bid_addr(p)
            (fvalue,) = wire.f32_values(p, 3, 1)
            self._write_register(bid, addr, int(fvalue), now_ns)
            return b"", "ok", (bid, addr, fvalue), nan
        if code == Code.TGPIO_ERR:
            return bytes([0, self.gripper.error]), "ok", (), nan
        if code == Code.RS485_RTU:
            reply, values = self._rs485(p, now_ns)
            return reply, "ok", values, nan
        if code in ZERO_REPLY_SIZES:
            return bytes(ZERO_REPLY_SIZES[code]), "ok", tuple(p[:16]), nan
        if code in ACK_CODES:
            return b"", "ok", tuple(p[:16]), nan
        self.unknown_codes[code] += 1
        log.warning("xArm emulator: unknown function code %d (%d payload bytes)", code, len(p))
        return b"", "unknown", tuple(p[:16]), nan

    def _motion_enable(self, axis: int, enable: bool) -> str:
        if axis not in (8, *range(1, N_JOINTS + 1)):
            return "bad_axis"
        self.motors_enabled = enable
        # Enabling or disabling motors leaves the arm stopped until set_state(0).
        self.state = State.STOPPED
        self.last_target_ns = None
        return "ok"

    def _set_mode(self, mode: int) -> str:
        try:
            self.mode = Mode(mode)
        except ValueError:
            return "unsupported_mode"
        self.state = State.STOPPED
        self.last_target_ns = None
        return "ok"

    def _set_state(self, value: int) -> str:
        if value == 0:
            if self.error_code:
                return "refused_error"
            if not self.motors_enabled:
                return "refused_motors_off"
            self.state = State.SLEEPING
            return "ok"
        if value == 3:
            if self.ready:
                self.state = State.PAUSED
            return "ok"
        if value == 4:
            self.state = State.STOPPED
            self.last_target_ns = None
            return "ok"
        return "bad_state"

    def _servo(self, target: tuple[float, ...], now_ns: int) -> tuple[str, float]:
        if self.mode != Mode.SERVO:
            return "ignored_mode", math.nan
        if not self.ready or self.state == State.PAUSED:
            return "not_ready", math.nan
        joints = target[:N_JOINTS]
        if any(not math.isfinite(q) for q in joints):
            self._fault(C23_JOINT_LIMIT)
            return "error_c23", math.nan
        cfg = self.config
        # A float32 command exactly at a limit must pass: compare with a small tolerance.
        tol = 1e-6
        if any(
            q < lo - tol or q > hi + tol
            for q, lo, hi in zip(joints, cfg.lower, cfg.upper, strict=True)
        ):
            self._fault(C23_JOINT_LIMIT)
            return "error_c23", math.nan
        prev = self.last_target_ns
        dt_ns = now_ns - prev if prev is not None else cfg.step_window_s * 1e9
        dt = min(max(dt_ns / 1e9, cfg.cycle_s), cfg.step_window_s)
        speeds = [abs(q - a) / dt for q, a in zip(joints, self.angles, strict=False)]
        implied = max(speeds)
        if implied > cfg.speed_limit:
            self._fault(C24_SPEED_LIMIT)
            return "error_c24", implied
        self.angles[:N_JOINTS] = list(joints)
        self.joint_speeds = [*speeds, 0.0]
        self.last_target_ns = now_ns
        return "ok", implied

    # --- tool RS485: gripper and tool-IO registers ---------------------------

    def _read_register(self, bid: int, addr: int, now_ns: int) -> int:
        if bid == RS485_HOST_ID and addr == REG_TGPIO_BAUD:
            return self.tgpio_baud_index
        if bid == GRIPPER_ID:
            regs = self._gripper_registers(now_ns)
            if addr == REG_CURR_POS:
                return round(self.gripper.position)
            if addr == REG_TARGET_POS:
                return self.gripper.target
            return regs.get(addr, 0)
        return 0

    def _write_register(self, bid: int, addr: int, value: int, now_ns: int) -> None:
        if bid == RS485_HOST_ID and addr == REG_TGPIO_BAUD_WRITE:
            self.tgpio_baud_index = value
        elif bid == GRIPPER_ID:
            self._gripper_write(
                addr,
                [value >> 16 & 0xFFFF, value & 0xFFFF]
                if addr == REG_TARGET_POS
                else [value & 0xFFFF],
                now_ns,
            )

    def _gripper_registers(self, now_ns: int) -> dict[int, int]:
        g = self.gripper
        g.advance(now_ns, self.config.gripper_pulses_per_rpm_s, self.config.gripper_default_speed)
        pos = round(g.position) & 0xFFFFFFFF
        tgt = g.target & 0xFFFFFFFF
        moving = g.enabled and round(g.position) != g.target
        return {
            REG_STATUS: 1 if moving else 0,
            REG_ERR_CODE: g.error,
            REG_CON_EN: int(g.enabled),
            REG_CON_MODE: g.mode,
            REG_POS_SPD: g.speed,
            REG_TARGET_POS: tgt >> 16,
            REG_TARGET_POS + 1: tgt & 0xFFFF,
            REG_CURR_POS: pos >> 16,
            REG_CURR_POS + 1: pos & 0xFFFF,
            REG_VERSION: GRIPPER_VERSION[0],
            REG_VERSION + 1: GRIPPER_VERSION[1],
            REG_VERSION + 2: GRIPPER_VERSION[2],
        }

    def _gripper_write(self, addr: int, regs: list[int], now_ns: int) -> None:
        g = self.gripper
        g.advance(now_ns, self.config.gripper_pulses_per_rpm_s, self.config.gripper_default_speed)
        for i, v in enumerate(regs):
            a = addr + i
            if a == REG_CON_EN:
                g.enabled = bool(v)
            elif a == REG_CON_MODE:
                g.mode = v
            elif a == REG_POS_SPD:
                g.speed = v
            elif a == REG_RESET_ERR:
                g.error = 0
            elif a == REG_MT_ZERO:
                g.position = 0.0
            elif a == REG_TARGET_POS and len(regs) >= i + 2:
                raw = (v << 16) | regs[i + 1]
                pulses = raw - (1 << 32) if raw & 0x80000000 else raw
                g.target = min(max(pulses, GRIPPER_MIN), GRIPPER_MAX)

    def _rs485(self, p: bytes, now_ns: int) -> tuple[bytes, tuple[float, ...]]:
        """Modbus RTU through the tool port: ``host_id, slave, fc, ...``; the reply
        is ``host_id`` then the slave's RTU answer (without CRC), as the SDK reads it."""
        if len(p) < 3:
            raise DecodeError("short", f"RS485 frame of {len(p)} bytes")
        host, slave, fc = p[0], p[1], p[2]
        if slave != GRIPPER_ID:
            # No device at that id: a gateway "target failed to respond" exception.
            return bytes([host, slave, fc | 0x80, 0x0B]), (host, slave, fc)
        if fc == 0x03:
            if len(p) < 7:
                raise DecodeError("short", "RTU read needs address and count")
            addr, count = struct.unpack_from(">HH", p, 3)
            if not 1 <= count <= MODBUS_MAX_READ:
                # Modbus "illegal data value": more registers than one reply can hold.
                return bytes([host, slave, fc | 0x80, 0x03]), (host, slave, fc, addr, count)
            regs = self._gripper_registers(now_ns)
            data = b"".join(struct.pack(">H", regs.get(addr + i, 0)) for i in range(count))
            return bytes([host, slave, fc, 2 * count]) + data, (host, slave, fc, addr, count)
        if fc == 0x10:
            if len(p) < 8:
                raise DecodeError("short", "RTU write needs address, count and byte count")
            addr, count = struct.unpack_from(">HH", p, 3)
            nbytes = p[7]
            if nbytes != 2 * count or len(p) < 8 + nbytes:
                raise DecodeError(
                    "bad_length", f"RTU write of {count} registers with {nbytes} bytes"
                )
            words = list(struct.unpack_from(f">{count}H", p, 8))
            self._gripper_write(addr, words, now_ns)
            return bytes([host, slave, fc]) + struct.pack(">HH", addr, count), (
                host,
                slave,
                fc,
                addr,
                *words,
            )
        return bytes([host, slave, fc | 0x80, 0x01]), (host, slave, fc)


def _u8s(p: bytes, n: int) -> tuple[int, ...]:
    if len(p) < n:
        raise DecodeError("short", f"need {n} bytes, have {len(p)}")
    return tuple(p[:n])


def _bid_addr(p: bytes) -> tuple[int, int]:
    if len(p) < 3:
        raise DecodeError("short", f"register access needs 3 bytes, have {len(p)}")
    return p[0], struct.unpack_from(">H", p, 1)[0]
