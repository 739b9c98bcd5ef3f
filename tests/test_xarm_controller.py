"""The xArm controller model, driven by the SDK's own command layer
(``UxbusCmdTcp``) over an in-memory port, with explicit time."""

from __future__ import annotations

import math
import queue
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from xarm.core.wrapper.uxbus_cmd_tcp import UxbusCmdTcp

from hrc.errors import ConfigError
from hrc.xarm import wire
from hrc.xarm.controller import (
    C23_JOINT_LIMIT,
    C24_SPEED_LIMIT,
    ControllerConfig,
    Mode,
    State,
    XArmController,
)
from hrc.xarm.wire import ReportKind, Request, RequestFramer

MS = 1_000_000


class Loop:
    """An SDK-shaped port: what the SDK writes goes through our framer and
    controller at the loop's clock; the reply is what the SDK reads back."""

    def __init__(self, ctrl: XArmController) -> None:
        self.ctrl = ctrl
        self.now_ns = 1_000 * MS
        self.framer = RequestFramer()
        self.rx: queue.Queue[bytes] = queue.Queue()

    def flush(self) -> int:
        return 0

    def write(self, data: bytes) -> int:
        for req in self.framer.feed(bytes(data)):
            self.rx.put(self.ctrl.handle(req, self.now_ns))
        return 0

    def read(self, timeout: float | None = None) -> bytes | int:
        try:
            return self.rx.get_nowait()
        except queue.Empty:
            return -1


def make(**kw: object) -> tuple[XArmController, Loop, UxbusCmdTcp]:
    ctrl = XArmController(ControllerConfig(**kw))  # type: ignore[arg-type]
    port = Loop(ctrl)
    cmd = UxbusCmdTcp(port)
    cmd.set_timeout(0.05)
    return ctrl, port, cmd


def ready_servo(cmd: UxbusCmdTcp) -> None:
    assert cmd.motion_en(8, 1)[0] == 0
    assert cmd.set_mode(1)[0] == 0
    assert cmd.set_state(0)[0] == 0


def servo(cmd: UxbusCmdTcp, q: list[float]) -> int:
    code: int = cmd.move_servoj([*q, 0.0], 0.0, 0.0, 0.0)[0]
    return code


def test_version_reply_as_the_sdk_parses_it() -> None:
    _, _, cmd = make()
    ret = cmd.get_version()
    assert ret[0] == 0
    text = "".join(map(chr, ret[1:]))
    assert text[: text.find("\0")] == "6,6,XI1304000000,AC1303000000,v2.5.0"


def test_not_ready_until_set_state_0() -> None:
    ctrl, _, cmd = make()
    assert ctrl.state == State.STOPPED
    cmd.motion_en(8, 1)
    assert not cmd.state_is_ready
    cmd.set_mode(1)
    assert ctrl.mode == Mode.SERVO
    assert ctrl.state == State.STOPPED
    assert not cmd.state_is_ready
    cmd.set_state(0)
    assert cmd.state_is_ready
    assert cmd.get_state()[1] == State.SLEEPING


def test_servo_latest_wins_and_read_back() -> None:
    ctrl, port, cmd = make()
    ready_servo(cmd)
    for i in range(1, 6):
        port.now_ns += 4 * MS
        assert servo(cmd, [0.001 * i] * 6) == 0
    ret = cmd.get_joint_pos()
    assert ret[1:7] == pytest.approx([0.005] * 6, abs=1e-7)
    assert cmd.get_state()[1] == State.MOVING
    port.now_ns += 500 * MS  # no more targets: the arm settles
    assert cmd.get_state()[1] == State.SLEEPING
    assert [r.outcome for r in ctrl.records if r.code == 29] == ["ok"] * 5


def test_speed_limit_raises_c24_and_needs_the_full_recovery() -> None:
    ctrl, port, cmd = make()
    ready_servo(cmd)
    port.now_ns += 4 * MS
    assert servo(cmd, [0.01] * 6) == 0  # 2.5 rad/s over one 4 ms cycle: allowed
    port.now_ns += 4 * MS
    ret = cmd.move_servoj([0.03] * 7, 0, 0, 0)  # 5 rad/s > pi rad/s
    assert ret[0] == 1  # UxbusState.ERR_CODE: the status byte's error bit
    assert ctrl.error_code == C24_SPEED_LIMIT
    assert ctrl.state == State.STOPPED
    assert not ctrl.motors_enabled
    rec = ctrl.records[-1]
    assert rec.outcome == "error_c24"
    assert rec.implied_speed == pytest.approx(5.0, rel=1e-3)
    assert cmd.get_err_code()[1:3] == [C24_SPEED_LIMIT, 0]
    # The arm stays where the last accepted target put it.
    assert cmd.get_joint_pos()[1] == pytest.approx(0.01, abs=1e-7)
    # Nothing moves, and set_state(0) is refused, until clean_error ...
    port.now_ns += 4 * MS
    servo(cmd, [0.011] * 6)
    assert ctrl.records[-1].outcome == "not_ready"
    cmd.set_state(0)
    assert ctrl.records[-1].outcome == "refused_error"
    cmd.clean_err()
    assert ctrl.error_code == 0
    cmd.set_state(0)
    assert ctrl.records[-1].outcome == "refused_motors_off"  # ... and motion_enable
    ready_servo(cmd)
    port.now_ns += 4 * MS
    assert servo(cmd, [0.011] * 6) == 0
    assert ctrl.records[-1].outcome == "ok"


def test_speed_is_judged_over_at_least_one_cycle_and_at_most_the_window() -> None:
    ctrl, port, cmd = make(speed_limit=1.0, cycle_s=0.004, step_window_s=0.1)
    ready_servo(cmd)
    port.now_ns += 4 * MS
    servo(cmd, [0.002] * 6)  # 0.5 rad/s
    servo(cmd, [0.0039] * 6)  # same instant: judged over 4 ms -> 0.475 rad/s
    assert [r.outcome for r in ctrl.records[-2:]] == ["ok", "ok"]
    port.now_ns += 10_000 * MS  # a long pause does not make a jump slow
    servo(cmd, [0.0, 0.2, 0.0, 0.0, 0.0, 0.0])  # 0.196 rad over 0.1 s = 1.96 rad/s > 1
    assert ctrl.error_code == C24_SPEED_LIMIT


def test_joint_limit_raises_c23() -> None:
    ctrl, port, cmd = make()
    ready_servo(cmd)
    port.now_ns += 100 * MS
    servo(cmd, [0.0, 0.0, 0.25, 0.0, 0.0, 0.0])  # J3 upper limit is 0.19198
    assert ctrl.error_code == C23_JOINT_LIMIT
    assert ctrl.records[-1].outcome == "error_c23"
    assert ctrl.angles[2] == 0.0


def test_nan_target_is_a_fault_not_a_crash() -> None:
    ctrl, port, cmd = make()
    ready_servo(cmd)
    port.now_ns += 4 * MS
    servo(cmd, [math.nan] * 6)
    assert ctrl.error_code == C23_JOINT_LIMIT


def test_servo_outside_servo_mode_is_ignored() -> None:
    ctrl, port, cmd = make()
    cmd.motion_en(8, 1)
    cmd.set_mode(0)
    cmd.set_state(0)
    port.now_ns += 4 * MS
    servo(cmd, [0.001] * 6)
    assert ctrl.records[-1].outcome == "ignored_mode"
    assert ctrl.angles[0] == 0.0


def test_injected_error_and_warning_in_status_and_report() -> None:
    ctrl, port, cmd = make()
    ready_servo(cmd)
    ctrl.inject_warning(11)
    assert cmd.get_state()[0] == 2  # UxbusState.WAR_CODE
    ctrl.inject_error(31)
    assert cmd.get_state()[0] == 1  # UxbusState.ERR_CODE
    rep = wire.decode_report(ReportKind.RICH, ctrl.report(ReportKind.RICH, port.now_ns))
    assert (rep.error_code, rep.warn_code, rep.state, rep.mode) == (31, 11, State.STOPPED, 1)
    assert rep.mtable == 0
    cmd.clean_war()
    cmd.clean_err()
    assert cmd.get_err_code()[1:3] == [0, 0]
    with pytest.raises(ValueError):
        ctrl.inject_error(0)


def test_report_reflects_latest_target_and_speed() -> None:
    ctrl, port, cmd = make()
    ready_servo(cmd)
    port.now_ns += 4 * MS
    servo(cmd, [0.004, 0, 0, 0, 0, 0])
    rep = wire.decode_report(ReportKind.RICH, ctrl.report(ReportKind.RICH, port.now_ns))
    assert rep.angles[0] == pytest.approx(0.004, abs=1e-7)
    assert rep.state == State.MOVING
    assert rep.mtable == rep.mtbrake == 0x3F
    assert rep.joint_speeds[0] == pytest.approx(0.04, rel=1e-3)  # over the 0.1 s window


def test_gripper_over_rs485_as_the_sdk_sends_it() -> None:
    ctrl, port, cmd = make()
    assert cmd.gripper_modbus_set_en(1)[0] == 0
    assert ctrl.gripper.enabled
    assert cmd.gripper_modbus_set_posspd(2000)[0] == 0
    assert cmd.gripper_modbus_set_pos(400)[0] == 0
    assert ctrl.gripper.target == 400
    ret = cmd.gripper_modbus_get_pos()
    assert ret == [0, 850]  # not moved yet: no time has passed
    port.now_ns += 200 * MS  # 2000 r/min * 0.5 pulse/s per r/min * 0.2 s = 200 pulses
    assert cmd.gripper_modbus_get_pos() == [0, 650]
    port.now_ns += 10_000 * MS
    assert cmd.gripper_modbus_get_pos() == [0, 400]
    assert cmd.gripper_modbus_get_errcode() == [0, 0]
    # The tool RS485 baud rate reads as 2 Mbaud, so the SDK's check passes at once.
    assert cmd.tgpio_addr_r16(0x0A0B) == [0, 11]


def test_gripper_register_commands_and_absent_device() -> None:
    # The SDK's gripper_set_en/gripper_get_pos take its (non-reentrant) command
    # lock twice and deadlock; the register commands they wrap work.
    ctrl, port, cmd = make()
    cmd.tgpio_addr_w16(0x0100, 1, bid=8)
    cmd.tgpio_addr_w32(0x0700, 100, bid=8)
    assert ctrl.gripper.enabled
    assert ctrl.gripper.target == 100
    port.now_ns += 10_000 * MS
    assert cmd.tgpio_addr_r32(0x0702, bid=8) == [0, 100]
    ret = cmd.tgpio_set_modbus(bytes([0x0A, 0x03, 0, 0, 0, 1]), 6)
    assert ret[0] == 0
    assert ret[1:5] == [9, 0x0A, 0x83, 0x0B]  # no such slave: gateway exception


def test_unknown_code_gets_an_empty_reply_and_is_counted() -> None:
    ctrl, _, cmd = make()
    ret = cmd.set_nu8(199, [1, 2], 2)
    assert ret[0] == 0
    assert ctrl.unknown_codes[199] == 1
    assert ctrl.records[-1].outcome == "unknown"


def test_getters_we_do_not_model_answer_zeros_of_the_right_size() -> None:
    _, _, cmd = make()
    ret = cmd.get_joint_tau()
    assert ret[0] == 0
    assert ret[1:] == [0.0] * 7


def test_short_payload_is_invalid_not_a_crash() -> None:
    ctrl = XArmController()
    reply = ctrl.handle(Request(1, 2, 29, b"\x00" * 8), 0)
    _, _, code, status, _ = wire.decode_reply(reply)
    assert code == 29
    assert status & wire.STATUS_INVALID
    assert ctrl.records[-1].outcome.startswith("bad_payload")


def test_standard_modbus_gets_an_exception() -> None:
    ctrl = XArmController()
    reply = ctrl.handle(Request(3, 0, 1, bytes([0x03, 0, 0, 0, 1])), 0)
    assert reply[7] == 0x83


def test_latency_and_jitter_are_bounded_and_seeded() -> None:
    a = XArmController(ControllerConfig(latency_s=0.002, jitter_s=0.001, seed=3))
    b = XArmController(ControllerConfig(latency_s=0.002, jitter_s=0.001, seed=3))
    da = [a.reply_delay_s() for _ in range(50)]
    assert da == [b.reply_delay_s() for _ in range(50)]
    assert all(0.002 <= d <= 0.003 for d in da)
    assert len(set(da)) > 1
    assert XArmController().reply_delay_s() == 0.0


@pytest.mark.parametrize(
    "kw",
    [
        {"speed_limit": 0.0},
        {"latency_s": -1.0},
        {"lower": (0.0,) * 5},
        {"lower": (1.0,) * 6, "upper": (0.0,) * 6},
        {"step_window_s": 0.001},
        {"version": "x" * 40},
    ],
)
def test_bad_config_is_a_config_error(kw: dict[str, object]) -> None:
    with pytest.raises(ConfigError):
        ControllerConfig(**kw)  # type: ignore[arg-type]


@given(
    st.integers(0, 255),
    st.sampled_from([2, 3]),
    st.binary(max_size=64),
    st.integers(0, 10**12),
)
@settings(max_examples=300)
def test_any_request_gets_a_well_formed_reply(
    code: int, proto: int, payload: bytes, t: int
) -> None:
    ctrl = XArmController()
    ctrl.motors_enabled = True
    ctrl.mode = Mode.SERVO
    ctrl.state = State.SLEEPING
    reply = ctrl.handle(Request(9, proto, code, payload), t)
    trans_id, protocol, rcode, _, _ = wire.decode_reply(reply)
    assert (trans_id, protocol, rcode) == (9, proto, code)
    assert ctrl.records[-1].code == code


@given(st.integers(0, 0xFFFF), st.integers(0, 0xFFFF))
def test_rs485_read_of_any_size_is_answered(addr: int, count: int) -> None:
    ctrl = XArmController()
    p = bytes([9, 8, 3]) + struct.pack(">HH", addr, count)
    wire.decode_reply(ctrl.handle(Request(1, 2, 124, p), 0))
