"""hrc-robot / hrc-human doctor, check-config and status: checks as data against fake
kernel files, real sockets on loopback, and the CLIs end to end."""

from __future__ import annotations

import json
import os
import socket
import stat
import threading
import time
import tomllib
from collections.abc import Iterator
from pathlib import Path

import pytest
from conftest import free_port

from hrc.cli import human as human_cli
from hrc.cli import robot as robot_cli
from hrc.human.subscriptions import SubscriberTable
from hrc.ops.doctor import (
    Check,
    Level,
    check_cpu_governor,
    check_ntp,
    check_rt_scheduling,
    check_serial_device,
    check_tcp,
    check_vicon_sdk,
    exit_code,
    format_report,
    rt_cgroup_runtime,
)
from hrc.ops.doctor_robot import human_checks, measure_servo, servo_check
from hrc.ops.status_server import StatusServer
from hrc.robot.config import RobotConfig, load_robot_config
from hrc.settings import from_mapping
from hrc.wire import Hello, Status

REPO = Path(__file__).resolve().parents[1]


# -- kernel files --------------------------------------------------------------


def _governors(root: Path, values: list[str]) -> Path:
    for i, g in enumerate(values):
        d = root / "devices" / "system" / "cpu" / f"cpu{i}" / "cpufreq"
        d.mkdir(parents=True)
        (d / "scaling_governor").write_text(g + "\n")
    return root


def test_governor(tmp_path: Path) -> None:
    assert check_cpu_governor(tmp_path / "none").level is Level.OK
    ok = check_cpu_governor(_governors(tmp_path / "a", ["performance"] * 4))
    assert ok.level is Level.OK
    assert "all 4 CPUs" in ok.found
    slow = check_cpu_governor(_governors(tmp_path / "b", ["performance", "powersave"]))
    assert slow.level is Level.WARN
    assert "cpu1 powersave" in slow.found
    assert "scaling_governor" in slow.fix


def _proc(root: Path, *, runtime: str, cgroup: str = "", capeff: str = "0") -> Path:
    (root / "self").mkdir(parents=True)
    (root / "sys" / "kernel").mkdir(parents=True)
    (root / "sys" / "kernel" / "sched_rt_runtime_us").write_text(runtime + "\n")
    (root / "self" / "cgroup").write_text(cgroup)
    (root / "self" / "status").write_text(f"Name:\tpython\nCapEff:\t{capeff}\n")
    return root


def test_rt_throttled_to_nothing_fails(tmp_path: Path) -> None:
    c = check_rt_scheduling(80, proc=_proc(tmp_path, runtime="0"), attempt=False)
    assert c.level is Level.FAIL
    assert "kernel.sched_rt_runtime_us=950000" in c.fix


def test_rt_group_scheduling_without_budget_fails(tmp_path: Path) -> None:
    proc = _proc(tmp_path / "proc", runtime="950000", cgroup="4:cpu,cpuacct:/system.slice/x\n")
    sysr = tmp_path / "sys"
    d = sysr / "fs" / "cgroup" / "cpu,cpuacct" / "system.slice" / "x"
    d.mkdir(parents=True)
    (d / "cpu.rt_runtime_us").write_text("0\n")
    assert rt_cgroup_runtime(proc, sysr) == 0
    c = check_rt_scheduling(80, proc=proc, sys_root=sysr, attempt=False)
    assert c.level is Level.FAIL
    assert "RT group scheduling" in c.found
    assert "cpu.rt_runtime_us" in c.fix


def test_rt_limits_decide_without_trying(tmp_path: Path) -> None:
    import resource  # noqa: PLC0415

    proc = _proc(tmp_path, runtime="950000", capeff=f"{1 << 23:x}")  # CAP_SYS_NICE
    assert check_rt_scheduling(80, proc=proc, attempt=False).level is Level.OK
    soft, _ = resource.getrlimit(resource.RLIMIT_RTPRIO)
    no_cap = check_rt_scheduling(80, proc=_proc(tmp_path / "b", runtime="-1"), attempt=False)
    if soft == resource.RLIM_INFINITY or soft >= 80:
        assert no_cap.level is Level.OK
    else:
        assert no_cap.level is Level.FAIL
        assert "LimitRTPRIO=80" in no_cap.fix


def test_rt_attempt_reports_what_the_kernel_says() -> None:
    c = check_rt_scheduling(80)
    assert c.level in (Level.OK, Level.FAIL)
    assert ("granted" in c.found) == (c.level is Level.OK)


def test_ntp_levels() -> None:
    assert check_ntp(5, probe=False).level is Level.WARN
    assert check_ntp(0, probe=False).level is Level.OK
    assert check_ntp(None, probe=False).level is Level.WARN
    assert check_ntp().level in (Level.OK, Level.WARN)


# -- devices and libraries -----------------------------------------------------


def test_serial_device_missing_says_how_to_bind(tmp_path: Path) -> None:
    c = check_serial_device(str(tmp_path / "hrc-glove"), rfcomm=str(tmp_path / "rfcomm0"))
    assert c.level is Level.FAIL
    assert "rfcomm bind 0" in c.fix
    (tmp_path / "rfcomm0").write_text("")
    c = check_serial_device(str(tmp_path / "hrc-glove"), rfcomm=str(tmp_path / "rfcomm0"))
    assert "99-hrc-glove.rules" in c.fix


def test_serial_device_must_be_a_tty(tmp_path: Path) -> None:
    f = tmp_path / "file"
    f.write_text("")
    assert "not a character device" in check_serial_device(str(f)).found


def test_serial_device_permissions(tmp_path: Path) -> None:
    link = tmp_path / "hrc-glove"
    link.symlink_to("/dev/null")  # a character device anyone may open
    ok = check_serial_device(str(link), uid=12345, groups=[])
    assert ok.level is Level.OK
    assert "/dev/null" in ok.found
    node = tmp_path / "tty"
    try:
        os.mknod(node, stat.S_IFCHR | 0o660, os.makedev(1, 3))
    except PermissionError:
        pytest.skip("mknod not permitted here")
    os.chown(node, 0, 20)
    node.chmod(0o660)  # mknod is subject to the umask
    denied = check_serial_device(str(node), uid=12345, groups=[])
    assert denied.level is Level.FAIL
    assert "usermod -aG" in denied.fix
    assert check_serial_device(str(node), uid=12345, groups=[20]).level is Level.OK


def test_vicon_sdk_only_fails_when_needed() -> None:
    assert check_vicon_sdk(needed=False).level is Level.OK
    needed = check_vicon_sdk(needed=True)
    assert needed.level is Level.FAIL
    assert "vicon_dssdk" in needed.found


def test_tcp_reachability() -> None:
    with socket.socket() as srv:
        srv.bind(("127.0.0.1", 0))
        srv.listen()
        port = srv.getsockname()[1]
        assert check_tcp("arm", "127.0.0.1", port).level is Level.OK
    refused = check_tcp("arm", "127.0.0.1", port, fix="power it")
    assert refused.level is Level.FAIL
    assert "refused" in refused.found
    assert refused.fix == "power it"


# -- the servo loop --------------------------------------------------------------


def test_servo_measurement_is_real() -> None:
    m = measure_servo(0.2, 4_000_000, realtime=False)
    assert m["ticks"] >= 40
    assert m["lateness_p50_us"] >= 0
    assert servo_check(m, realtime=False).level in (Level.OK, Level.WARN, Level.FAIL)


@pytest.mark.parametrize(
    ("m", "level"),
    [
        ({"lateness_p99_us": 40.0, "misses": 0, "stalls": 0, "ticks": 750}, Level.OK),
        ({"lateness_p99_us": 40.0, "misses": 2, "stalls": 1, "ticks": 750}, Level.WARN),
        ({"lateness_p99_us": 4000.0, "misses": 90, "stalls": 9, "ticks": 750}, Level.FAIL),
        ({"lateness_p99_us": float("nan"), "ticks": 0}, Level.FAIL),
    ],
)
def test_servo_goal(m: dict[str, float], level: Level) -> None:
    c = servo_check(m, realtime=False)
    assert c.level is level
    assert (c.fix != "") or level is Level.OK


def test_servo_not_real_time_when_asked_is_a_warning() -> None:
    m = {"lateness_p99_us": 40.0, "misses": 0, "stalls": 0, "ticks": 750, "sched_fifo": 0.0}
    assert servo_check(m, realtime=True).level is Level.WARN


# -- report ----------------------------------------------------------------------


def test_report_and_exit_code() -> None:
    checks = [Check("a", Level.OK, "fine"), Check("b", Level.WARN, "meh", "do x")]
    assert exit_code(checks) == 0
    text = format_report([*checks, Check("c", Level.FAIL, "bad", "do y\nthen z")])
    assert "[fail] c  bad" in text
    assert "-> then z" in text
    assert text.endswith("3 checks: 1 failed, 1 warnings")
    assert exit_code([Check("c", Level.FAIL, "bad")]) == 1


# -- peers on loopback -------------------------------------------------------------


class FakeDaemon(threading.Thread):
    """A UDP socket answered by real answering code: the human daemon's
    SubscriberTable (pings, status) or the robot daemon's StatusServer."""

    def __init__(self, kind: str) -> None:
        super().__init__(daemon=True)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = int(self.sock.getsockname()[1])
        self.kind = kind
        self.stop = threading.Event()
        self.table = SubscriberTable(
            7,
            allow=("127.0.0.1/32",),
            lease_s=3.0,
            max_subscribers=2,
            hello=lambda lease: Hello(software="fake", markers=("a",), lease_ms=lease),
            status=lambda: Status(uptime_s=12.0, counters={"glove_rate_hz": 87.0}),
        )
        self.server = StatusServer()

    def run(self) -> None:
        while not self.stop.is_set():
            try:
                data, addr = self.sock.recvfrom(2048)
            except TimeoutError:
                continue
            now = time.monotonic_ns()
            if self.kind == "human":
                for reply, peer in self.table.handle(data, addr, now, now):
                    self.sock.sendto(reply, peer)
            else:
                out = self.server.answer(data, addr, lambda: {"fault": "", "frames": 3})
                if out:
                    self.sock.sendto(out, addr)
        self.sock.close()


@pytest.fixture
def human_peer() -> Iterator[FakeDaemon]:
    d = FakeDaemon("human")
    d.start()
    yield d
    d.stop.set()
    d.join(2)


@pytest.fixture
def robot_peer() -> Iterator[FakeDaemon]:
    d = FakeDaemon("robot")
    d.start()
    yield d
    d.stop.set()
    d.join(2)


def test_human_daemon_status_and_clock(human_peer: FakeDaemon) -> None:
    import asyncio  # noqa: PLC0415

    got = asyncio.run(human_checks("127.0.0.1", human_peer.port))
    assert [c.name for c in got] == ["human daemon", "clock offset"]
    assert got[0].level is Level.OK
    assert "glove 87.0 Hz" in got[0].found
    assert got[1].level in (Level.OK, Level.WARN)  # a loaded VM can exceed 2 ms
    assert "8 pongs" in got[1].found


def test_human_daemon_missing() -> None:
    import asyncio  # noqa: PLC0415

    port = free_port()
    got = asyncio.run(human_checks("127.0.0.1", port, timeout_s=0.3))
    assert got[0].level is Level.FAIL
    assert "network.allow" in got[0].fix


# -- CLIs --------------------------------------------------------------------------


def test_check_config_round_trips(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # The shipped file with its key where `make install` puts one (here: a tmp key).
    key = tmp_path / "hrc.key"
    assert robot_cli.main(["keygen", "-o", str(key)]) == 0
    cfg = tmp_path / "robot.toml"
    shipped = (REPO / "daemons" / "robot.toml").read_text()
    cfg.write_text(shipped.replace("/etc/hrc/hrc.key", str(key)))
    capsys.readouterr()
    assert robot_cli.main(["check-config", "--config", str(cfg)]) == 0
    text = capsys.readouterr().out
    again = from_mapping(RobotConfig, tomllib.loads(text), source="out")
    assert again == load_robot_config(cfg)
    assert robot_cli.main(["check-config", "--config", str(cfg), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["servo"]["realtime"] is True


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ('[intent]\nmodel = "bundled:intent.onnx"\n[servo]\nperiod_ms = 0.5\n',
         "[servo] period_ms"),
        ('[intent]\nmodel = "bundled:intent.onnx"\nthreshold = 1.5\n', "[intent] threshold"),
        ('[intent]\nmodel = "bundled:intent.onnx"\n[network]\nhuman_port = 70000\n',
         "[network] human_port"),
        ('[intent]\nmodel = "bundled:intent.onnx"\n[servo]\nperiod = 4\n', "[servo] period"),
        ('[intent]\nmodel = "junk.onnx"\n', "[intent] model"),
        ('[intent]\nmodel = "bundled:intent.onnx"\n[responses]\nwave = "junk.onnx"\n',
         "[responses] wave"),
    ],
)
def test_check_config_rejects_with_file_and_key(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], body: str, message: str
) -> None:
    (tmp_path / "junk.onnx").write_bytes(b"not a model")
    cfg = tmp_path / "robot.toml"
    cfg.write_text(body + "[security]\ninsecure = true\n")
    assert robot_cli.main(["check-config", "--config", str(cfg)]) == 78  # EX_CONFIG
    err = capsys.readouterr().err
    assert f"{cfg}: {message}: " in err
    assert "Traceback" not in err


def test_status_cli(robot_peer: FakeDaemon, capsys: pytest.CaptureFixture[str]) -> None:
    assert robot_cli.main(["status", "--port", str(robot_peer.port)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["frames"] == 3
    assert out["fault"] == ""
    assert robot_cli.main(["status", "--config", "daemons/robot-sim.toml"]) == 2
    assert "network.bind_port: is 0" in capsys.readouterr().err
    robot_peer.stop.set()
    robot_peer.join(2)
    assert robot_cli.main(["status", "--port", str(robot_peer.port), "--timeout", "0.3"]) == 2
    assert "is hrc-robot running" in capsys.readouterr().err


def test_robot_doctor_cli(
    tmp_path: Path, human_peer: FakeDaemon, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = tmp_path / "robot.toml"
    cfg.write_text(
        f'[network]\nhuman_host = "127.0.0.1"\nhuman_port = {human_peer.port}\n'
        '[intent]\nmodel = "bundled:intent.onnx"\n'
    )
    rc = robot_cli.main(["doctor", "--config", str(cfg), "--seconds", "0.2", "--json"])
    checks = json.loads(capsys.readouterr().out)
    names = [c["name"] for c in checks]
    for name in ("real-time scheduling", "locked memory", "CPU frequency governor",
                 "servo loop lateness", "arm", "human daemon", "clock offset",
                 "system clock sync"):
        assert name in names
    by = {c["name"]: c for c in checks}
    assert by["human daemon"]["level"] == "ok"
    assert by["arm"]["level"] == "ok"  # the sim arm
    assert rc == (1 if any(c["level"] == "fail" for c in checks) else 0)


def test_human_doctor_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                          robot_peer: FakeDaemon) -> None:
    rc = human_cli.main(["doctor", "--config", "daemons/human-sim.toml",
                         "--peer", f"127.0.0.1:{robot_peer.port}", "--timeout", "0.3"])
    text = capsys.readouterr().out
    assert "[  ok] glove device" in text
    assert "[  ok] robot daemon" in text
    assert "this host's hrc-human" in text  # not running here: a warning, not a failure
    assert rc == 0
    assert human_cli.main(["doctor", "--config", "daemons/human.toml", "--json"]) == 1
    checks = {c["name"]: c for c in json.loads(capsys.readouterr().out)}
    assert checks["glove device"]["level"] == "fail"  # /dev/hrc-glove is not here
    assert checks["Vicon DataStream SDK"]["level"] == "fail"


def test_human_doctor_rejects_a_bad_peer(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        human_cli.main(["doctor", "--config", "daemons/human-sim.toml", "--peer", "nohost"])
    assert "HOST:PORT" in capsys.readouterr().err
