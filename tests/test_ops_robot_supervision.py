"""The robot daemon under systemd's eye: READY/STATUS/STOPPING, WATCHDOG=1 only while
the servo path is alive, and `status_request` answered on its UDP port."""

from __future__ import annotations

import asyncio
import contextlib
import os
import signal
import socket
import time
from pathlib import Path

import pytest
from conftest import async_wait_until, free_port
from hypothesis import given, settings
from hypothesis import strategies as st

from hrc.errors import TransportError
from hrc.human.status_client import query_status
from hrc.ops.liveness import ServoLiveness
from hrc.ops.sdnotify import Notifier
from hrc.ops.status_server import StatusServer, flatten_status
from hrc.robot.config import load_robot_config
from hrc.robot.daemon import RobotDaemon
from hrc.robot.intent.build import random_weights, save_model
from hrc.robot.intent.model_spec import ModelSpec
from hrc.wire import ControlDatagram, Ping, Status, StatusRequest, decode_datagram, encode_control
from hrc.wire.status_parts import merge_parts, split_status


def robot_config(tmp: Path) -> Path:
    save_model(tmp / "intent.onnx", random_weights(seed=1), ModelSpec())
    cfg = tmp / "robot.toml"
    # Nobody listens on human_port: the daemon idles, which is all this needs.
    cfg.write_text(
        f'[network]\nhuman_host = "127.0.0.1"\nhuman_port = {free_port()}\n'
        '[intent]\nmodel = "intent.onnx"\n',
        encoding="utf-8",
    )
    return cfg


def _drain(sock: socket.socket) -> list[dict[str, str]]:
    out = []
    sock.setblocking(False)
    while True:
        try:
            data = sock.recv(4096)
        except BlockingIOError:
            return out
        out.append(dict(line.split("=", 1) for line in data.decode().splitlines()))


def _watchdogs(msgs: list[dict[str, str]]) -> int:
    return sum("WATCHDOG" in m for m in msgs)


async def _scenario(cfg: Path, notify_path: str, sock: socket.socket) -> dict[str, object]:
    rd = RobotDaemon(load_robot_config(cfg))
    # When the notifier ticks (it reads its clock once per tick): the test waits on it.
    ticks: list[float] = []

    def clock() -> float:
        ticks.append(time.monotonic())
        return ticks[-1]

    # WatchdogSec=300ms: fed every 0.1 s; STATUS refreshed every 0.3 s.
    rd.notifier = Notifier(notify_path, 0.3, status_every_s=0.3, clock=clock)
    ping_s = rd.notifier.ping_period_s
    seen: list[dict[str, str]] = []

    def collect() -> None:  # systemd's side: read every notification as it comes
        seen.extend(_drain(sock))

    loop = asyncio.get_running_loop()
    loop.add_reader(sock.fileno(), collect)
    task = asyncio.create_task(rd.run())
    await asyncio.wait_for(rd.ready.wait(), 60)
    assert rd._transport is not None
    port = rd._transport.get_extra_info("sockname")[1]
    got: dict[str, object] = {}
    try:
        await async_wait_until(lambda: _watchdogs(seen) >= 3, what="3 WATCHDOG=1")
        got["healthy"], mark = list(seen), len(seen)
        got["status"] = await query_status("127.0.0.1", port, timeout_s=5.0)
        # A reported arm fault: the servo process is alive, so the watchdog stays fed.
        rd.state.fault, rd._arm_fault = "arm error 24: C24 (test)", True

        def fed_after_fault() -> bool:
            shown = [
                i
                for i, m in enumerate(seen[mark:], mark)
                if m.get("STATUS", "").startswith("FAULT: arm error 24")
            ]
            return bool(shown) and _watchdogs(seen[shown[0] :]) >= 3

        await async_wait_until(fed_after_fault, what="the FAULT status, then 3 WATCHDOG=1")
        got["arm_fault"] = seen[mark:]
        rd.state.fault, rd._arm_fault = "", False
        # A servo process that stops (SIGSTOP: no heartbeats, nothing ticks).
        pid = rd.servo.process.pid
        assert pid
        os.kill(pid, signal.SIGSTOP)
        # The heartbeat goes stale (0.5 s) and the fault is taken, in one loop pass
        # that then withholds the watchdog; what was sent before is in the socket.
        await async_wait_until(lambda: rd.state.fault, what="the stalled servo's fault")
        collect()
        mark, t_fault = len(seen), time.monotonic()
        # The notifier keeps ticking for several ping periods (a WATCHDOG=1 would be
        # due at each): none may be sent. Each tick's datagram is queued when sent.
        await async_wait_until(
            lambda: sum(t > t_fault for t in ticks) >= 3 and ticks[-1] > t_fault + 3 * ping_s,
            what="the notifier ticking for 3 ping periods",
        )
        collect()
        got["stalled"] = seen[mark:]
        got["fault"] = rd.state.fault
    finally:
        if rd.servo.process.pid:
            with contextlib.suppress(ProcessLookupError):
                os.kill(rd.servo.process.pid, signal.SIGCONT)
        rd.stop()
        await asyncio.wait_for(task, 30)
        loop.remove_reader(sock.fileno())
        collect()  # STOPPING=1 was sent before run() returned
    got["stopping"] = seen[-1:]
    return got


def test_watchdog_status_and_status_requests(tmp_path: Path) -> None:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    path = str(tmp_path / "notify")
    sock.bind(path)
    try:
        got = asyncio.run(asyncio.wait_for(_scenario(robot_config(tmp_path), path, sock), 120))
    finally:
        sock.close()
    healthy = got["healthy"]
    assert isinstance(healthy, list)
    assert healthy[0]["READY"] == "1"
    assert "listening on 127.0.0.1:" in healthy[0]["STATUS"]
    assert _watchdogs(healthy) >= 3

    status = got["status"]
    assert isinstance(status, Status)
    c = status.counters
    assert c["fault"] == ""
    assert c["servo_alive"] is True
    assert c["frames"] == 0
    assert isinstance(c["servo.ticks"], int)
    assert c["status_server.answered"] == 0  # counted before this answer
    assert status.uptime_s > 0

    arm = got["arm_fault"]
    assert isinstance(arm, list)
    assert _watchdogs(arm) >= 3
    assert any(m.get("STATUS", "").startswith("FAULT: arm error 24") for m in arm)

    stalled = got["stalled"]
    assert isinstance(stalled, list)
    assert not any("WATCHDOG" in m for m in stalled)
    assert "heartbeat" in str(got["fault"])
    stopping = got["stopping"]
    assert isinstance(stopping, list)
    assert stopping[-1]["STOPPING"] == "1"


def test_status_request_from_an_unknown_host_is_not_answered() -> None:
    server = StatusServer(allow=("192.168.1.10",))
    req = encode_control(ControlDatagram(7, 0, StatusRequest()))
    assert server.answer(req, ("10.0.0.5", 4000), dict) is None
    assert server.answer(req, ("192.168.1.10", 4000), dict)
    assert server.answer(req, ("::ffff:127.0.0.1", 4000, 0, 0), dict)
    assert server.answer(req, ("::1", 4000, 0, 0), dict)
    assert server.answer(req, ("not-an-ip", 4000), dict) is None


def test_only_status_requests_are_answered() -> None:
    server = StatusServer()
    ping = encode_control(ControlDatagram(7, 0, Ping(id=1, t1_ns=5)))
    assert server.answer(ping, ("127.0.0.1", 4000), dict) is None
    assert server.answer(b"\x00garbage", ("127.0.0.1", 4000), dict) is None


def test_answers_are_rate_limited() -> None:
    now = [0.0]
    server = StatusServer(max_per_s=5, clock=lambda: now[0])
    req = encode_control(ControlDatagram(7, 0, StatusRequest()))
    replies = [server.answer(req, ("127.0.0.1", 1), dict) for _ in range(8)]
    assert sum(bool(r) for r in replies) == 5
    assert replies[-1] == b""  # handled, not answered
    assert server.counters["rate_limited"] == 3
    now[0] += 1.0
    assert server.answer(req, ("127.0.0.1", 1), dict)


def test_reply_decodes_to_the_flattened_status() -> None:
    server = StatusServer()
    req = encode_control(ControlDatagram(7, 0, StatusRequest()))
    status = {"fault": "", "servo": {"ticks": 5, "lateness_us": {"p99": 12.5, "max": float("nan")}}}
    reply = server.answer(req, ("127.0.0.1", 1), lambda: status)
    assert reply
    d = decode_datagram(reply)
    assert isinstance(d, ControlDatagram)
    assert isinstance(d.message, Status)
    assert d.message.counters["servo.ticks"] == 5
    assert d.message.counters["servo.lateness_us.p99"] == 12.5
    assert "servo.lateness_us.max" not in d.message.counters  # NaN is left out


_values = st.recursive(
    st.one_of(
        st.none(),
        st.booleans(),
        st.integers(-(1 << 40), 1 << 40),
        st.floats(allow_nan=True, allow_infinity=True),
        st.text(max_size=300) | st.just("x" * 300),
    ),
    lambda inner: st.dictionaries(st.text(min_size=1, max_size=30), inner, max_size=6),
    max_leaves=40,
)


@settings(max_examples=60)
@given(st.dictionaries(st.text(min_size=1, max_size=40), _values, max_size=80), st.floats(0, 1e9))
def test_any_status_fits_control_datagrams(status: dict[str, object], uptime: float) -> None:
    flat = flatten_status(status)
    parts = split_status(uptime, flat, answer=1)
    backs = []
    for part in parts:  # each part one valid datagram
        back = decode_datagram(encode_control(ControlDatagram(1, 2, part)))
        assert isinstance(back, ControlDatagram)
        assert isinstance(back.message, Status)
        backs.append(back.message)
    counters = dict(merge_parts(backs).counters)
    omitted = counters.pop("counters_omitted", 0)
    for k, v in counters.items():
        assert flat[k] == v
    assert len(counters) + omitted == len(flat)  # what is left out is counted


def test_liveness_policy() -> None:
    live = ServoLiveness(stall_s=1.0)
    kw = {"process_alive": True, "heartbeat_fresh": True}
    assert live.update(0.0, running=False, ticks=10, **kw) == ""
    assert live.update(0.5, running=True, ticks=10, **kw) == ""
    assert live.update(1.2, running=True, ticks=40, **kw) == ""  # ticking
    assert live.update(2.0, running=True, ticks=40, **kw) == ""
    assert "not ticked" in live.update(2.3, running=True, ticks=40, **kw)
    assert live.update(2.4, running=False, ticks=40, **kw) == ""  # idle is fine
    assert "stale" in live.update(2.5, running=False, ticks=40, process_alive=True,
                                  heartbeat_fresh=False)
    assert "exited" in live.update(2.6, running=False, ticks=None, process_alive=False,
                                   heartbeat_fresh=False)


def test_status_client_names_the_daemon_that_did_not_answer() -> None:
    port = free_port()
    with pytest.raises(TransportError, match=f"127.0.0.1:{port}"):
        asyncio.run(query_status("127.0.0.1", port, timeout_s=0.3))


def test_status_allow_extends_who_may_ask() -> None:
    import pytest  # noqa: PLC0415

    from hrc.ops.status_server import StatusServer  # noqa: PLC0415
    from hrc.robot.config import RobotNetworkConfig  # noqa: PLC0415

    net = RobotNetworkConfig(status_allow=("10.0.0.0/24",))
    server = StatusServer(allow=(net.human_host, *net.status_allow))
    assert server.permitted("10.0.0.7") and server.permitted("127.0.0.1")
    assert not server.permitted("10.0.1.7")
    with pytest.raises(ValueError, match="status_allow"):
        RobotNetworkConfig(status_allow=("not-a-net",))
