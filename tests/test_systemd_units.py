"""The shipped systemd units and udev rule: `systemd-analyze verify` clean, hardened,
and the settings the daemons depend on (notify + watchdog, RT limits, the glove's tty)."""

from __future__ import annotations

import configparser
import re
import shutil
import subprocess
from pathlib import Path

import pytest
from conftest import require_tool

from hrc.ops.problems import EXIT_CONFIG
from hrc.robot.servo.process import ServoProcessConfig

SYSTEMD = Path(__file__).resolve().parents[1] / "systemd"
UNITS = ("hrc-human.service", "hrc-robot.service", "hrc-rfcomm.service")


def unit(name: str) -> dict[str, dict[str, list[str]]]:
    """section -> key -> every value (systemd keys repeat)."""
    out: dict[str, dict[str, list[str]]] = {}
    section = ""
    for raw in (SYSTEMD / name).read_text(encoding="utf-8").splitlines():
        line = raw.strip()
        if not line or line.startswith(("#", ";")):
            continue
        if line.startswith("["):
            section = line.strip("[]")
            out.setdefault(section, {})
            continue
        key, sep, value = line.partition("=")
        assert sep, f"{name}: not a key=value line: {raw!r}"
        out[section].setdefault(key.strip(), []).append(value.strip())
    return out


@pytest.fixture
def staged(tmp_path: Path) -> Path:
    """The units with their executables pointed at stand-ins (verify checks they exist)."""
    bindir = tmp_path / "bin"
    bindir.mkdir()
    for exe in ("hrc-human", "hrc-robot", "rfcomm"):
        p = bindir / exe
        p.write_text("#!/bin/sh\nexit 0\n", encoding="utf-8")
        p.chmod(0o755)
    out = tmp_path / "units"
    out.mkdir()
    for name in UNITS:
        text = (SYSTEMD / name).read_text(encoding="utf-8")
        text = text.replace("/opt/hrc/bin/", f"{bindir}/").replace(
            "/usr/bin/rfcomm", f"{bindir}/rfcomm"
        )
        (out / name).write_text(text, encoding="utf-8")
    shutil.copytree(SYSTEMD / "hrc-human.service.d", out / "hrc-human.service.d")
    return out


def test_systemd_analyze_verify_is_clean(staged: Path) -> None:
    tool = require_tool("systemd-analyze")
    res = subprocess.run(
        [tool, "verify", "--man=no", *(f"./{u}" for u in UNITS)],
        cwd=staged,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    # verify exits 0 for unknown keys too; any message at all is a defect here.
    assert res.returncode == 0, res.stderr
    assert res.stderr.strip() == "", res.stderr


@pytest.mark.parametrize("name", ["hrc-human.service", "hrc-robot.service"])
def test_hardening_exposure_stays_low(staged: Path, name: str) -> None:
    tool = require_tool("systemd-analyze")
    res = subprocess.run(
        [tool, "security", "--offline=yes", "--no-pager", f"./{name}"],
        cwd=staged,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    m = re.search(r"Overall exposure level for \S+: ([0-9.]+)", res.stdout + res.stderr)
    assert m is not None, res.stdout + res.stderr
    assert float(m.group(1)) <= 2.5, res.stdout


@pytest.mark.parametrize("name", ["hrc-human.service", "hrc-robot.service"])
def test_daemon_units_notify_watchdog_restart_user(name: str) -> None:
    s = unit(name)["Service"]
    assert s["Type"] == ["notify"]
    assert s["NotifyAccess"] == ["main"]
    assert re.fullmatch(r"\d+s", s["WatchdogSec"][0])
    assert s["Restart"] == ["on-failure"]
    assert s["User"] == ["hrc"]
    for key in ("ProtectSystem", "PrivateTmp", "NoNewPrivileges"):
        assert s[key] == ["strict" if key == "ProtectSystem" else "yes"], key
    assert s["StateDirectory"] == ["hrc"]
    assert s["LogsDirectory"] == ["hrc"]
    daemon = name.removeprefix("hrc-").removesuffix(".service")
    assert s["ExecStart"][0].endswith(f"run --config /etc/hrc/{daemon}.toml")


@pytest.mark.parametrize("name", ["hrc-human.service", "hrc-robot.service"])
def test_a_config_error_is_not_restarted(name: str) -> None:
    # `run` exits EXIT_CONFIG after one journal line per problem: restarting cannot
    # fix a configuration, so the unit must not loop into start-limit-hit.
    s = unit(name)["Service"]
    assert s["Restart"] == ["on-failure"]
    assert s["RestartPreventExitStatus"] == [str(EXIT_CONFIG)]
    assert EXIT_CONFIG == 78  # sysexits EX_CONFIG, as the docs and the units say


def test_robot_unit_permits_what_the_servo_process_asks_for() -> None:
    s = unit("hrc-robot.service")["Service"]
    assert int(s["LimitRTPRIO"][0]) >= ServoProcessConfig().priority
    assert s["LimitMEMLOCK"] == ["infinity"]
    assert s.get("RestrictRealtime", ["no"]) == ["no"]
    assert s["KillMode"] == ["mixed"]  # the daemon stops its servo process itself
    assert s["ExecReload"] == ["/bin/kill -HUP $MAINPID"]  # SIGHUP = recover


def test_the_syscall_filter_keeps_sched_fifo_and_mlockall() -> None:
    FILTER = unit("hrc-robot.service")["Service"]["SystemCallFilter"]  # noqa: N806
    tool = require_tool("systemd-analyze")
    listed = subprocess.run(
        [tool, "syscall-filter", "--no-pager", *FILTER],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    ).stdout
    # @system-service pulls in @resources and @memlock; resolve them too.
    groups = re.findall(r"^\s+(@[\w-]+)$", listed, re.M)
    resolved = subprocess.run(
        [tool, "syscall-filter", "--no-pager", *groups],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    ).stdout
    names = set(re.findall(r"^\s+([a-z_0-9]+)$", listed + resolved, re.M))
    assert {"sched_setscheduler", "sched_setaffinity", "mlockall"} <= names


def test_human_unit_reaches_the_glove_tty() -> None:
    s = unit("hrc-human.service")["Service"]
    assert s["SupplementaryGroups"] == ["dialout"]
    assert "PrivateDevices" not in s  # it would hide /dev/rfcomm0
    assert s["DevicePolicy"] == ["closed"]
    assert {"char-rfcomm rw", "char-pts rw", "/dev/ptmx rw"} <= set(s["DeviceAllow"])
    assert "SIGHUP" not in " ".join(s.get("ExecReload", []))  # SIGHUP would stop hrc-human


def test_glove_drop_in_names_the_udev_symlink() -> None:
    cfg = configparser.ConfigParser(interpolation=None)
    cfg.read(SYSTEMD / "hrc-human.service.d" / "10-glove-device.conf")
    device = cfg["Unit"]["BindsTo"]
    assert cfg["Unit"]["After"] == device
    tool = shutil.which("systemd-escape")
    expected = "dev-hrc\\x2dglove.device"
    if tool is not None:
        expected = subprocess.run(
            [tool, "--path", "--suffix=device", "/dev/hrc-glove"],
            capture_output=True,
            text=True,
            timeout=30,
            check=True,
        ).stdout.strip()
    assert device == expected


_UDEV_TOKEN = re.compile(r'\s*([A-Z_]+(?:\{[^}]+\})?)\s*(==|!=|\+=|-=|:=|=)\s*"([^"]*)"\s*(?:,|$)')


def udev_rules(text: str) -> list[list[tuple[str, str, str]]]:
    rules = []
    for raw in text.splitlines():
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        pos, tokens = 0, []
        while pos < len(line):
            m = _UDEV_TOKEN.match(line, pos)
            assert m is not None, f"not a udev token at {line[pos:]!r}"
            tokens.append((m.group(1), m.group(2), m.group(3)))
            pos = m.end()
        rules.append(tokens)
    return rules


def test_udev_rule_tags_rfcomm_for_systemd_with_a_stable_name() -> None:
    rules = udev_rules((SYSTEMD / "99-hrc-glove.rules").read_text(encoding="utf-8"))
    assert len(rules) == 1
    (rule,) = rules
    assert ("SUBSYSTEM", "==", "tty") in rule
    assert ("TAG", "+=", "systemd") in rule
    assert ("SYMLINK", "+=", "hrc-glove") in rule
    assert ("GROUP", "=", "dialout") in rule
    kernel = next(v for k, op, v in rule if k == "KERNEL" and op == "==")
    assert re.fullmatch(kernel.replace("*", ".*").replace("[0-9]", "[0-9]"), "rfcomm0")


def test_the_udev_token_parser_rejects_garbage() -> None:
    with pytest.raises(AssertionError, match="not a udev token"):
        udev_rules('KERNEL=="rfcomm0" SUBSYSTEM=="tty"')  # a missing comma
    with pytest.raises(AssertionError, match="not a udev token"):
        udev_rules("KERNEL==rfcomm0")
