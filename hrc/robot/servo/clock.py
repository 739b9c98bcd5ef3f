"""Absolute-deadline sleeping on CLOCK_MONOTONIC, and real-time process setup.

A relative ``sleep(period - elapsed)`` accumulates every oversleep; sleeping to an
absolute deadline does not (FIELD-NOTES section 6). The kernel wakes us a little
late, so we sleep to ``spin_ns`` before the deadline and busy-wait the rest.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys
import time
from typing import Protocol

CLOCK_MONOTONIC = 1
TIMER_ABSTIME = 1
_EINTR = 4
MCL_CURRENT = 1
MCL_FUTURE = 2
DEFAULT_SPIN_NS = 300_000


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


def _load_libc() -> ctypes.CDLL | None:
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        fn = libc.clock_nanosleep
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Timespec), ctypes.c_void_p]
    fn.restype = ctypes.c_int
    return libc


_LIBC = _load_libc()
#: True when ``sleep_until`` uses clock_nanosleep(TIMER_ABSTIME); False on the
#: portable ``time.sleep`` fallback (non-Linux, or no libc).
ABSOLUTE_SLEEP: bool = _LIBC is not None


def monotonic_ns() -> int:
    """CLOCK_MONOTONIC in ns: the same clock clock_nanosleep sleeps on (Linux)."""
    return time.monotonic_ns()


def _abs_sleep(deadline_ns: int) -> None:
    assert _LIBC is not None
    ts = _Timespec(deadline_ns // 1_000_000_000, deadline_ns % 1_000_000_000)
    # clock_nanosleep returns the error number itself; an absolute sleep is
    # simply restarted after a signal, the deadline does not move.
    while _LIBC.clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, ctypes.byref(ts), None) == _EINTR:
        pass


def sleep_until(
    deadline_ns: int, spin_ns: int = DEFAULT_SPIN_NS, *, absolute: bool | None = None
) -> None:
    """Return at ``deadline_ns`` (monotonic), never before it.

    ``absolute`` forces the clock_nanosleep path (True) or the fallback (False);
    None picks clock_nanosleep when available.
    """
    use_abs = ABSOLUTE_SLEEP if absolute is None else (absolute and ABSOLUTE_SLEEP)
    wake = deadline_ns - spin_ns
    if use_abs:
        if wake > time.monotonic_ns():
            _abs_sleep(wake)
    else:
        remaining = wake - time.monotonic_ns()
        if remaining > 0:
            time.sleep(remaining / 1e9)
    while time.monotonic_ns() < deadline_ns:
        pass


class Clock(Protocol):
    """What the servo loop needs from time; tests substitute a fake one."""

    def now_ns(self) -> int: ...

    def sleep_until(self, deadline_ns: int) -> None: ...


class MonotonicClock:
    """The real clock: CLOCK_MONOTONIC, clock_nanosleep then a short spin."""

    def __init__(self, spin_ns: int = DEFAULT_SPIN_NS) -> None:
        self.spin_ns = spin_ns

    def now_ns(self) -> int:
        return time.monotonic_ns()

    def sleep_until(self, deadline_ns: int) -> None:
        sleep_until(deadline_ns, self.spin_ns)


def realtime_setup(
    priority: int = 80, cpu: int | None = None, lock_memory: bool = True
) -> dict[str, bool | str]:
    """Try SCHED_FIFO, CPU affinity and mlockall; report what succeeded.

    Never raises for a missing permission or platform feature: the loop still
    runs without them, only with worse tails.
    """
    out: dict[str, bool | str] = {
        "clock": "clock_nanosleep" if ABSOLUTE_SLEEP else "time.sleep",
    }
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        out["sched_fifo"] = True
    except (OSError, AttributeError, ValueError):
        out["sched_fifo"] = False
    if cpu is None:
        out["affinity"] = False
    else:
        try:
            os.sched_setaffinity(0, {cpu})
            out["affinity"] = True
        except (OSError, AttributeError, ValueError):
            out["affinity"] = False
    out["mlockall"] = False
    if lock_memory and _LIBC is not None:
        try:
            out["mlockall"] = _LIBC.mlockall(MCL_CURRENT | MCL_FUTURE) == 0
        except AttributeError:
            out["mlockall"] = False
    return out
