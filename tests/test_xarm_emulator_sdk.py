"""The unmodified xarm-python-sdk against the emulator on free ports."""

from __future__ import annotations

import itertools
import math
import socket
import threading
import time
from collections.abc import Callable, Iterator

import pytest
from conftest import wait_until
from xarm.wrapper import XArmAPI

from hrc.errors import HrcError
from hrc.xarm import (
    C24_SPEED_LIMIT,
    EmulatorConfig,
    EmulatorThread,
    XArmPorts,
    assert_no_uds,
    sdk_pointed_at,
    uds_files,
)
from hrc.xarm.controller import ControllerConfig
from hrc.xarm.wire import ReportKind, ReportSplitter, decode_report


@pytest.fixture(autouse=True)
def no_uds_redirect() -> Iterator[None]:
    # The SDK would use /tmp/xarmcontroller_uds_<port> instead of TCP: refuse to
    # run with one, and never leave one behind.
    assert uds_files() == []
    yield
    assert uds_files() == []


def wait_for(pred: Callable[[], bool]) -> bool:
    return bool(wait_until(pred))


@pytest.fixture
def emu_arm() -> Iterator[tuple[EmulatorThread, XArmAPI]]:
    with EmulatorThread(EmulatorConfig.free_ports()) as emu, sdk_pointed_at(emu.ports):
        arm = XArmAPI("127.0.0.1", is_radian=True, forbid_uds=True)
        try:
            assert arm.connected
            yield emu, arm
        finally:
            arm.disconnect()


def test_full_sdk_sequence(emu_arm: tuple[EmulatorThread, XArmAPI]) -> None:
    emu, arm = emu_arm
    assert arm.version_number == (2, 5, 0)
    assert arm.motion_enable(True) == 0
    assert arm.set_mode(1) == 0
    assert arm.set_state(0) == 0
    assert wait_for(lambda: arm.mode == 1 and arm.state in (1, 2))
    # 250 Hz servo stream, 0.4 s of a slow sine on every joint.
    period = 0.004
    t0 = time.monotonic()
    last: list[float] = []
    for i in range(100):
        last = [0.05 * math.sin(2 * math.pi * 1.0 * i * period)] * 6
        assert arm.set_servo_angle_j(last, is_radian=True) == 0
        time.sleep(max(0.0, t0 + (i + 1) * period - time.monotonic()))  # pacing: 250 Hz
    code, angles = arm.get_servo_angle(is_radian=True)
    assert code == 0
    assert angles[:6] == pytest.approx(last, abs=1e-5)
    # The report stream follows too (rich report, ~5 Hz).
    assert wait_for(lambda: arm.angles[:6] == pytest.approx(last, abs=1e-5))
    assert arm.error_code == 0
    assert arm.warn_code == 0
    # Gripper through the RS485 pass-through.
    assert arm.set_gripper_enable(True) == 0
    assert arm.set_gripper_position(400, wait=False) == 0
    assert wait_for(lambda: arm.get_gripper_position() == (0, 400))
    recs = emu.records()
    servo = [r for r in recs if r.code == 29]
    assert len(servo) == 100
    assert all(r.outcome == "ok" for r in servo)
    assert servo[-1].values[:6] == pytest.approx(last, abs=1e-6)
    assert all(b.t_ns >= a.t_ns for a, b in itertools.pairwise(servo))
    assert emu.call(lambda c: dict(c.unknown_codes)) == {}


def test_error_callback_recovery_and_speed_fault(emu_arm: tuple[EmulatorThread, XArmAPI]) -> None:
    emu, arm = emu_arm
    seen: list[dict[str, int]] = []
    lock = threading.Lock()

    def on_change(item: dict[str, int]) -> None:
        with lock:
            seen.append(dict(item))

    arm.register_error_warn_changed_callback(on_change)
    arm.motion_enable(True)
    arm.set_mode(1)
    arm.set_state(0)
    emu.inject_warning(11)
    emu.inject_error(31)
    assert wait_for(lambda: arm.error_code == 31 and arm.warn_code == 11)
    assert wait_for(lambda: any(s["error_code"] == 31 for s in seen))
    assert arm.state == 4
    assert arm.clean_warn() == 1  # done; the reply still flags the pending error
    assert arm.clean_error() == 0
    assert wait_for(lambda: arm.error_code == 0 and arm.warn_code == 0)
    assert wait_for(lambda: any(s["error_code"] == 0 and s["warn_code"] == 0 for s in seen[-1:]))
    # A jump the joint-speed limit forbids: C24, then the documented recovery.
    assert arm.motion_enable(True) == 0
    assert arm.set_mode(1) == 0
    assert arm.set_state(0) == 0
    arm.set_servo_angle_j([0.0, 1.0, 0.0, 0.0, 0.0, 0.0], is_radian=True)
    assert wait_for(lambda: arm.error_code == C24_SPEED_LIMIT)
    assert emu.call(lambda c: c.error_code) == C24_SPEED_LIMIT
    arm.clean_error()
    arm.motion_enable(True)
    arm.set_mode(1)
    arm.set_state(0)
    assert arm.set_servo_angle_j([0.0, 0.001, 0, 0, 0, 0], is_radian=True) == 0
    assert emu.records()[-1].outcome == "ok"


def test_drop_connections_is_seen_by_the_sdk(emu_arm: tuple[EmulatorThread, XArmAPI]) -> None:
    emu, arm = emu_arm
    assert emu.drop_connections() >= 2  # control + report
    assert wait_for(lambda: not arm.connected)


def test_report_ports_stream_constant_lengths_at_their_rates() -> None:
    cfg = EmulatorConfig.free_ports(ControllerConfig())
    with EmulatorThread(cfg) as emu:
        for kind, port, hz in (
            (ReportKind.REAL, emu.ports.real, 100),
            (ReportKind.RICH, emu.ports.rich, 5),
        ):
            sp = ReportSplitter()
            pkts: list[bytes] = []
            with socket.create_connection(("127.0.0.1", port), timeout=2) as s:
                t0 = time.monotonic()
                while time.monotonic() - t0 < 0.45:
                    pkts += sp.feed(s.recv(65536))
            assert all(len(p) == kind.length for p in pkts)
            assert not sp.errors
            expected = 0.45 * hz
            assert expected * 0.5 <= len(pkts) <= expected + 2
            decode_report(kind, pkts[-1])


def test_ports_the_sdk_would_confuse_are_refused() -> None:
    with pytest.raises(HrcError, match="control"):
        XArmPorts(40000, 40001, 40002, 40003).check()
    XArmPorts(40000, 40002, 40003, 40004).check()
    assert_no_uds()  # none exists (the fixture checked): no error


def test_emulator_thread_reports_a_busy_port() -> None:
    with EmulatorThread(EmulatorConfig.free_ports()) as emu:
        busy = emu.ports.control
        cfg = EmulatorConfig(ports=XArmPorts(busy, 0, 0, 0))
        with pytest.raises(HrcError, match="cannot listen"):
            EmulatorThread(cfg).start()
