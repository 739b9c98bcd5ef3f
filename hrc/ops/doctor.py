"""Host checks before a session, as data: ``hrc-robot doctor``, ``hrc-human doctor``.

Each check returns a ``Check``: its name, a level (ok / warn / fail), what was
found, and, when not ok, what to change, with the exact setting. The checks
read the kernel's own files (``/proc``, ``/sys``) under a root that tests
replace, and try the operation itself where that is cheap and harmless
(SCHED_FIFO on a short-lived thread, ``mlockall`` then ``munlockall``), since a
limit that looks right can still be blocked (RT group scheduling, a cgroup).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import enum
import errno
import grp
import importlib.util
import json
import os
import resource
import socket
import stat
import threading
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Final

CAP_SYS_NICE: Final[int] = 23
CAP_IPC_LOCK: Final[int] = 14
TIME_ERROR: Final[int] = 5  # adjtimex(2): the clock is not synchronised
LIMITS_FILE: Final[str] = "/etc/security/limits.d/hrc.conf"


class Level(enum.StrEnum):
    OK = "ok"
    WARN = "warn"
    FAIL = "fail"


@dataclass(frozen=True, slots=True)
class Check:
    name: str
    level: Level
    found: str
    fix: str = ""

    def as_dict(self) -> dict[str, str]:
        return {k: str(v) for k, v in asdict(self).items()}


def format_report(checks: Sequence[Check]) -> str:
    """A table for people: one line per check, the fix indented under it."""
    width = max((len(c.name) for c in checks), default=0)
    lines = []
    for c in checks:
        lines.append(f"[{c.level.value:>4}] {c.name:<{width}}  {c.found}")
        if c.fix and c.level is not Level.OK:
            lines += [f"       {'':<{width}}  -> {part}" for part in c.fix.split("\n")]
    fails = sum(c.level is Level.FAIL for c in checks)
    warns = sum(c.level is Level.WARN for c in checks)
    lines.append(f"{len(checks)} checks: {fails} failed, {warns} warnings")
    return "\n".join(lines)


def report_json(checks: Sequence[Check]) -> str:
    return json.dumps([c.as_dict() for c in checks], indent=2)


def exit_code(checks: Sequence[Check]) -> int:
    """0 when nothing failed (warnings allowed), 1 otherwise."""
    return 1 if any(c.level is Level.FAIL for c in checks) else 0


# -- helpers -------------------------------------------------------------------


def _read(path: Path) -> str | None:
    try:
        return path.read_text(encoding="utf-8").strip()
    except OSError:
        return None


def capabilities(proc: Path = Path("/proc")) -> int:
    """This process' effective capability mask (0 when unknown)."""
    text = _read(proc / "self" / "status") or ""
    for line in text.splitlines():
        if line.startswith("CapEff:"):
            try:
                return int(line.split()[1], 16)
            except (IndexError, ValueError):
                return 0
    return 0


def _limit_text(value: int) -> str:
    return "unlimited" if value == resource.RLIM_INFINITY else str(value)


def _try_fifo(priority: int) -> str:
    """'' when SCHED_FIFO at ``priority`` was granted to a thread, else the error."""
    result: list[str] = []

    def attempt() -> None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        except (OSError, AttributeError, ValueError) as exc:
            result.append(str(exc))
        else:
            result.append("")

    t = threading.Thread(target=attempt, name="doctor-fifo")  # the thread ends: nothing stays RT
    t.start()
    t.join()
    return result[0] if result else "no result"


def rt_cgroup_runtime(proc: Path = Path("/proc"), sys_root: Path = Path("/sys")) -> int | None:
    """cpu.rt_runtime_us of this process' cgroup (v1 with RT group scheduling), or None."""
    text = _read(proc / "self" / "cgroup") or ""
    for line in text.splitlines():
        parts = line.split(":", 2)
        if len(parts) == 3 and "cpu" in parts[1].split(","):
            base = sys_root / "fs" / "cgroup" / parts[1]
            value = _read(base / parts[2].lstrip("/") / "cpu.rt_runtime_us")
            if value is None:
                value = _read(
                    sys_root / "fs" / "cgroup" / "cpu" / parts[2].lstrip("/") / "cpu.rt_runtime_us"
                )
            try:
                return int(value) if value is not None else None
            except ValueError:
                return None
    return None


# -- real time -----------------------------------------------------------------


def check_rt_scheduling(
    priority: int,
    *,
    proc: Path = Path("/proc"),
    sys_root: Path = Path("/sys"),
    attempt: bool = True,
) -> Check:
    """Can the servo process get SCHED_FIFO at ``priority``, and what blocks it."""
    name = "real-time scheduling"
    soft, _hard = resource.getrlimit(resource.RLIMIT_RTPRIO)
    cap = bool(capabilities(proc) >> CAP_SYS_NICE & 1)
    runtime = _read(proc / "sys" / "kernel" / "sched_rt_runtime_us")
    group = rt_cgroup_runtime(proc, sys_root)
    error = _try_fifo(priority) if attempt else ""
    found = (
        f"RLIMIT_RTPRIO {_limit_text(soft)}, CAP_SYS_NICE {'yes' if cap else 'no'},"
        f" sched_rt_runtime_us {runtime if runtime is not None else '?'}"
        + (f", cgroup cpu.rt_runtime_us {group}" if group is not None else "")
    )
    if runtime == "0":
        return Check(
            name,
            Level.FAIL,
            found + "; the kernel gives RT tasks no time",
            "sysctl -w kernel.sched_rt_runtime_us=950000 (persist in /etc/sysctl.d/90-hrc.conf)",
        )
    if group == 0:
        return Check(
            name,
            Level.FAIL,
            found + "; RT group scheduling gives this cgroup no RT time",
            "give the cgroup RT time: echo 950000 > .../cpu.rt_runtime_us of this"
            " cgroup (docker: --cpu-rt-runtime=950000), or boot a kernel without"
            " CONFIG_RT_GROUP_SCHED",
        )
    permitted = cap or soft == resource.RLIM_INFINITY or soft >= priority
    if attempt and error:
        why = f"SCHED_FIFO {priority} refused ({error})"
        fix = (
            f"under systemd: LimitRTPRIO={priority} in hrc-robot.service (shipped);"
            f" by hand: '{LIMITS_FILE}: hrc - rtprio {priority}' and log in again"
        )
        if permitted:
            fix = (
                "the limit allows it but the kernel refused: RT group scheduling or a"
                " container; check cpu.rt_runtime_us of this cgroup"
            )
        return Check(name, Level.FAIL, f"{found}; {why}", fix)
    if not permitted:
        return Check(
            name,
            Level.FAIL,
            found,
            f"LimitRTPRIO={priority} in hrc-robot.service, or"
            f" '{LIMITS_FILE}: hrc - rtprio {priority}'",
        )
    return Check(name, Level.OK, found + f"; SCHED_FIFO {priority} granted")


def check_memlock(*, proc: Path = Path("/proc"), attempt: bool = True) -> Check:
    """Can the servo process lock its memory (mlockall), and how much."""
    name = "locked memory"
    soft, _hard = resource.getrlimit(resource.RLIMIT_MEMLOCK)
    cap = bool(capabilities(proc) >> CAP_IPC_LOCK & 1)
    found = f"RLIMIT_MEMLOCK {_limit_text(soft)}, CAP_IPC_LOCK {'yes' if cap else 'no'}"
    fix = (
        "LimitMEMLOCK=infinity in hrc-robot.service (shipped); by hand:"
        f" '{LIMITS_FILE}: hrc - memlock unlimited' and log in again"
    )
    if attempt:
        path = ctypes.util.find_library("c") or "libc.so.6"
        try:
            libc = ctypes.CDLL(path, use_errno=True)
            ok = libc.mlockall(1) == 0  # MCL_CURRENT
            err = ctypes.get_errno()
            libc.munlockall()
        except (OSError, AttributeError):
            return Check(name, Level.WARN, found + "; mlockall unavailable here", "")
        if not ok:
            return Check(name, Level.FAIL, f"{found}; mlockall failed ({os.strerror(err)})", fix)
    if soft != resource.RLIM_INFINITY and not cap:
        # MCL_FUTURE: every later allocation counts against the limit.
        return Check(name, Level.WARN, found + "; the servo process may outgrow it", fix)
    return Check(name, Level.OK, found + ("; mlockall works" if attempt else ""))


def check_cpu_governor(sys_root: Path = Path("/sys")) -> Check:
    name = "CPU frequency governor"
    cpus = sorted(
        (sys_root / "devices" / "system" / "cpu").glob("cpu[0-9]*/cpufreq/scaling_governor")
    )
    if not cpus:
        return Check(name, Level.OK, "no cpufreq interface (a VM, or a fixed clock)")
    governors = {p.parent.parent.name: _read(p) or "?" for p in cpus}
    other = {c: g for c, g in governors.items() if g != "performance"}
    if not other:
        return Check(name, Level.OK, f"performance on all {len(governors)} CPUs")
    found = ", ".join(f"{c} {g}" for c, g in sorted(other.items())[:4])
    if len(other) > 4:
        found += f" (+{len(other) - 4} more)"
    return Check(
        name,
        Level.WARN,
        found,
        "echo performance | sudo tee /sys/devices/system/cpu/cpu*/cpufreq/scaling_governor"
        " (persist: cpupower frequency-set -g performance, package linux-cpupower)",
    )


# -- devices and libraries -----------------------------------------------------


def check_serial_device(
    port: str,
    *,
    uid: int | None = None,
    groups: Sequence[int] | None = None,
    rfcomm: str = "/dev/rfcomm0",
) -> Check:
    """The glove's tty: present, a character device, readable and writable by us."""
    name = "glove device"
    p = Path(port)
    if not p.exists():
        if os.path.exists(rfcomm) and p.name == "hrc-glove":
            return Check(
                name,
                Level.FAIL,
                f"{port} missing but {rfcomm} exists",
                "install the udev rule: sudo cp systemd/99-hrc-glove.rules"
                " /etc/udev/rules.d/ && sudo udevadm control --reload"
                " && sudo udevadm trigger",
            )
        return Check(
            name,
            Level.FAIL,
            f"{port} does not exist",
            "pair the HC-05 (bluetoothctl: scan on, pair MAC, trust MAC), then"
            " sudo rfcomm bind 0 MAC 1 (or enable hrc-rfcomm.service); see"
            " docs/hardware.md",
        )
    real = p.resolve()
    try:
        st = real.stat()
    except OSError as exc:
        return Check(name, Level.FAIL, f"{port}: {exc.strerror}", "")
    if not stat.S_ISCHR(st.st_mode):
        return Check(
            name,
            Level.FAIL,
            f"{port} -> {real} is not a character device",
            "glove.port must name the serial device (e.g. /dev/hrc-glove)",
        )
    try:
        group = grp.getgrgid(st.st_gid).gr_name
    except KeyError:
        group = str(st.st_gid)
    mode = stat.filemode(st.st_mode)
    found = f"{port} -> {real} ({mode}, group {group})"
    uid = os.geteuid() if uid is None else uid
    groups = os.getgroups() if groups is None else groups
    can = uid == 0 or (
        (st.st_uid == uid and st.st_mode & 0o600 == 0o600)
        or (st.st_gid in groups and st.st_mode & 0o060 == 0o060)
        or st.st_mode & 0o006 == 0o006
    )
    if not can:
        return Check(
            name,
            Level.FAIL,
            found + "; this user cannot open it",
            f"sudo usermod -aG {group} $USER and log in again (hrc-human.service"
            " has SupplementaryGroups=dialout)",
        )
    return Check(name, Level.OK, found)


def check_vicon_sdk(needed: bool) -> Check:
    name = "Vicon DataStream SDK"
    spec = importlib.util.find_spec("vicon_dssdk")
    if spec is not None:
        return Check(name, Level.OK, f"vicon_dssdk at {spec.origin}")
    if not needed:
        return Check(name, Level.OK, "not installed (not used by this configuration)")
    return Check(
        name,
        Level.FAIL,
        "vicon_dssdk is not importable",
        "install the Python package from Vicon's DataStream SDK into hrc's"
        " environment: /opt/hrc/bin/python -m pip install"
        " <SDK>/Linux64/python (docs/mocap.md)",
    )


# -- network and clocks ----------------------------------------------------------


def check_tcp(name: str, host: str, port: int, *, timeout_s: float = 1.0, fix: str = "") -> Check:
    """A TCP connect (and close) to ``host:port``: nothing is sent."""
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            pass
    except OSError as exc:
        why = "timed out" if isinstance(exc, TimeoutError) else (exc.strerror or str(exc))
        if exc.errno == errno.ECONNREFUSED:
            why = "connection refused"
        return Check(name, Level.FAIL, f"{host}:{port}: {why}", fix)
    return Check(name, Level.OK, f"{host}:{port} accepts connections")


def ntp_state() -> int | None:
    """adjtimex(2)'s clock state (5 = not synchronised), None where unavailable."""
    path = ctypes.util.find_library("c") or "libc.so.6"
    try:
        libc = ctypes.CDLL(path, use_errno=True)
        buf = ctypes.create_string_buffer(512)  # struct timex, zeroed: modes = 0 reads only
        state = int(libc.adjtimex(buf))
    except (OSError, AttributeError):
        return None
    return None if state < 0 else state


def check_ntp(state: int | None = None, *, probe: bool = True) -> Check:
    name = "system clock sync"
    if probe and state is None:
        state = ntp_state()
    if state is None:
        return Check(name, Level.WARN, "cannot read the kernel clock state", "")
    if state == TIME_ERROR:
        return Check(
            name,
            Level.WARN,
            "the system clock is not NTP-synchronised",
            "timedatectl set-ntp true (systemd-timesyncd) or install chrony, on both"
            " hosts, so wall-clock times in captures and logs line up",
        )
    return Check(name, Level.OK, f"synchronised (adjtimex state {state})")


def summarise(checks: Sequence[Check]) -> dict[str, Any]:
    return {"checks": [c.as_dict() for c in checks], "exit": exit_code(checks)}


__all__ = [
    "Check",
    "Level",
    "capabilities",
    "check_cpu_governor",
    "check_memlock",
    "check_ntp",
    "check_rt_scheduling",
    "check_serial_device",
    "check_tcp",
    "check_vicon_sdk",
    "exit_code",
    "format_report",
    "ntp_state",
    "report_json",
    "rt_cgroup_runtime",
    "summarise",
]
