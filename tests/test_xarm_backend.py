"""The xarm backend through the real xarm-python-sdk against our controller emulator:
streaming from the servo process, the error path with recovery, connection loss."""

from __future__ import annotations

import functools
import socket
import time

import numpy as np
import pytest
from conftest import wait_until

from hrc.errors import TransportError
from hrc.robot.arm.xarm import XArm, XArmSettings
from hrc.robot.servo.process import ServoProcess, ServoProcessConfig
from hrc.xarm.emulator import EmulatorConfig, EmulatorThread
from hrc.xarm.sdk_ports import XArmPorts, uds_files

SERVO = 29


@pytest.fixture(autouse=True)
def _no_uds_redirect():
    assert not uds_files(), "an SDK UDS redirect file exists: the SDK would not use TCP"
    yield
    assert not uds_files()


@pytest.fixture
def emu():
    with EmulatorThread(EmulatorConfig.free_ports()) as e:
        yield e


def settings(emu: EmulatorThread) -> XArmSettings:
    return XArmSettings(host="127.0.0.1", ports=emu.ports)


def servo_records(emu: EmulatorThread) -> list:
    return [r for r in emu.records() if r.code == SERVO]


def wave(seconds: float) -> np.ndarray:
    n = round(seconds * 250)
    t = np.arange(n) / 250.0
    traj = np.zeros((n, 7))
    # Starts at rest and stays inside the speed/acceleration limits: no clamping.
    traj[:, 0] = 0.3 * (1 - np.cos(2 * np.pi * 0.5 * t))
    traj[:, 1] = -0.2 * (1 - np.cos(2 * np.pi * 0.25 * t))
    traj[:, 6] = np.where(t < seconds / 2, 100.0, 700.0)  # one gripper change mid-way
    return traj


def run(sp: ServoProcess, traj: np.ndarray, timeout_s: float, *, during=None) -> object:
    n = len(sp.results)
    sp.send_trajectory(traj)
    started = time.monotonic()
    todo = [during] if during is not None else []

    def finished() -> bool:
        sp.heartbeat()
        if todo and time.monotonic() - started > todo[0][0]:
            todo.pop()[1]()  # the scenario's fault, once its moment has come
        return len(sp.results) > n

    wait_until(finished, timeout_s, "the trajectory's result")
    return sp.results[-1]


def test_backend_connects_in_servo_mode_and_reads_back(emu: EmulatorThread) -> None:
    arm = XArm(settings(emu))
    arm.connect()
    try:
        assert np.allclose(arm.joints()[:6], 0.0)
        for k in range(1, 26):
            arm.servo_j(np.full(6, 0.002 * k))
        wait_until(  # latest wins
            lambda: np.allclose(arm.joints()[:6], 0.05, atol=1e-5), what="the latest target"
        )
        assert arm.error_code == 0
    finally:
        arm.close()


def test_a_dead_port_is_a_clear_error() -> None:
    socks = [socket.socket() for _ in range(4)]
    for s in socks:
        s.bind(("127.0.0.1", 0))
    free = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()  # nothing listens there now
    ports = XArmPorts(*free)
    with pytest.raises(TransportError, match=r"xArm at 127\.0\.0\.1"):
        XArm(XArmSettings(host="127.0.0.1", ports=ports)).connect()


@pytest.mark.slow
def test_a_trajectory_streams_complete_and_in_order_with_gripper_changes(emu) -> None:
    traj = wave(10.0)
    sp = ServoProcess(functools.partial(XArm, settings(emu)), ServoProcessConfig())
    sp.start()
    try:
        res = run(sp, traj, 60.0)
    finally:
        sp.close()
    assert res.arm_error == 0 and res.rows_sent == len(traj)
    recs = servo_records(emu)
    q = np.array([r.values[:6] for r in recs])
    # Every row arrives, in order, equal to the trajectory (float32 on the wire);
    # the approach comes before it and braking (none needed here) after it.
    start = res.approach_ticks
    got = q[start : start + len(traj)]
    assert got.shape == (len(traj), 6)
    assert np.max(np.abs(got - traj[:, :6])) < 1e-6
    t = np.array([r.t_ns for r in recs], dtype=np.int64)[start : start + len(traj)]
    dt_ms = np.diff(t) / 1e6
    assert np.median(dt_ms) == pytest.approx(4.0, abs=0.3)
    print(f"arrival interval p50 {np.median(dt_ms):.2f} ms, p99 {np.percentile(dt_ms, 99):.2f} ms")
    grips = [r for r in emu.records() if r.name.startswith("rs485") or "grip" in r.name]
    assert grips, "the gripper change reached the controller"
    # The gripper's round trips do not open a gap in the servo stream: the
    # interval around each gripper command stays under 8 ms (a host stall can
    # still do that anywhere; the servo loop counts those as stalls).
    for g in grips:
        i = int(np.searchsorted(t, g.t_ns))
        if 0 < i < len(t):
            assert (t[i] - t[i - 1]) / 1e6 < 8.0 or res.stalls > 0


@pytest.mark.slow
def test_an_injected_error_stops_the_trajectory_and_recovery_restores_servo_mode(emu) -> None:
    sp = ServoProcess(functools.partial(XArm, settings(emu)), ServoProcessConfig())
    sp.start()
    try:
        res = run(sp, wave(4.0), 60.0, during=(1.0, lambda: emu.inject_error(24)))
        assert res.arm_error == 24 and "C24" in res.arm_message
        assert res.rows_sent < 1000  # stopped well before the end
        sp.recover()
        wait_until(lambda: (sp.heartbeat(), sp.recoveries)[1], what="the recovery")
        assert sp.recoveries == [(0, "")]
        after = run(sp, wave(0.5), 60.0)
        assert after.arm_error == 0 and after.rows_sent == 125
    finally:
        sp.close()


@pytest.mark.slow
def test_connection_loss_stops_and_reports_without_hanging(emu) -> None:
    sp = ServoProcess(functools.partial(XArm, settings(emu)), ServoProcessConfig())
    sp.start()
    try:
        res = run(sp, wave(6.0), 60.0, during=(1.0, emu.stop))
        assert res.arm_error < 0, res  # a connection failure, not a controller code
        assert res.rows_sent < 250 * 6  # it ended on the lost link, not at the end
        assert sp.child_alive()  # the servo process reports; it does not die with the link
    finally:
        sp.close()


@pytest.mark.slow
def test_bench_xarm_runs_against_the_emulator_process() -> None:
    from hrc.bench import xarm as bench  # noqa: PLC0415

    r = bench.run(commands=200)
    assert r["arm_error"] == 0
    assert r["back_to_back"]["rate_hz"] > 250  # the SDK alone is faster than the servo rate
    for key in ("ours_250hz_gripper_on_change", "thesis_250hz_gripper_every_tick"):
        assert 150 < r[key]["rate_hz"] < 260
    assert "rate ours / thesis" in bench.format_table(r)
