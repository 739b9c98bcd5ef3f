"""Shared fixtures: where the shared sample data lives, and the CI skip policy."""

from __future__ import annotations

import asyncio
import os
import shutil
import socket
import time
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import pytest
from hypothesis import Phase, settings

IN_CI = os.environ.get("CI", "").lower() == "true"


def shared_dir() -> Path | None:
    env = os.environ.get("HRC_SHARED")
    candidates = [Path(env)] if env else []
    candidates.append(Path(__file__).resolve().parents[2] / "shared")
    for c in candidates:
        if (c / "samples").is_dir():
            return c
    return None


def require_tool(name: str) -> str:
    """Path of an external tool; skip without it, but fail under CI=true."""
    path = shutil.which(name)
    if path is None:
        msg = f"{name} is not installed (install it to run this test)"
        if IN_CI:
            pytest.fail(f"CI=true: {msg}")
        pytest.skip(msg)
    return path


T = TypeVar("T")

#: How long a test waits for a condition before it fails: generous, because a
#: loaded 2-core CI machine can be slow; a condition that holds returns at once.
WAIT_S = 30.0


def wait_until(
    cond: Callable[[], T], timeout_s: float = WAIT_S, what: str = "", poll_s: float = 0.005
) -> T:
    """Poll ``cond`` until it returns something truthy (returned); fail after the
    bounded timeout, saying ``what`` was awaited. Never a fixed sleep."""
    end = time.monotonic() + timeout_s
    while True:
        got = cond()
        if got:
            return got
        if time.monotonic() > end:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what or cond}")
        time.sleep(poll_s)


async def async_wait_until(
    cond: Callable[[], T], timeout_s: float = WAIT_S, what: str = "", poll_s: float = 0.005
) -> T:
    """``wait_until`` on an event loop: the loop keeps running while it waits."""
    end = time.monotonic() + timeout_s
    while True:
        got = cond()
        if got:
            return got
        if time.monotonic() > end:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what or cond}")
        await asyncio.sleep(poll_s)


def udp_bound(port: int, host: str = "127.0.0.1") -> bool:
    """Whether something has bound ``host:port`` for UDP (a listener is up): a bind
    of our own fails then. A condition to wait on instead of a settling sleep, for a
    listener on this test's own event loop: the probe's brief bind can never
    interleave with the listener's. Another process signals its own readiness."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_DGRAM) as s:
        try:
            s.bind((host, port))
        except OSError:
            return True
    return False


async def stdout_lines(capsys: pytest.CaptureFixture[str], n: int) -> list[str]:
    """Wait (bounded) until the code under test has printed ``n`` lines; all of them."""
    lines: list[str] = []

    def enough() -> bool:
        lines.extend(capsys.readouterr().out.splitlines())
        return len(lines) >= n

    await async_wait_until(enough, what=f"{n} lines on stdout")
    return lines


_HANDED_OUT: set[int] = set()


def free_port(host: str = "127.0.0.1") -> int:
    """A port free on ``host`` for both UDP and TCP, never one this run handed out before.

    Tests bind this (or port 0), never a daemon's default port: another program may
    hold 47700 on a user's machine."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    for _ in range(200):
        with socket.socket(family, socket.SOCK_DGRAM) as s:
            s.bind((host, 0))
            port = int(s.getsockname()[1])
        if port in _HANDED_OUT:
            continue
        try:
            with socket.socket(family, socket.SOCK_STREAM) as t:
                t.bind((host, port))
        except OSError:
            continue
        _HANDED_OUT.add(port)
        return port
    raise RuntimeError(f"no free port on {host}")


@pytest.fixture
def samples_dir() -> Path:
    d = shared_dir()
    if d is None:
        msg = "shared/samples not found (set HRC_SHARED to the folder holding samples/)"
        if IN_CI:
            pytest.fail(f"CI=true: {msg}")
        pytest.skip(msg)
    return d / "samples"


# Hypothesis: a quick default for every test run; HYPOTHESIS_PROFILE=thorough for
# a long search (a benchmark-style run, not part of the test command).
# The "explain" phase can take minutes on a failure; the shrunk example is enough.
_PHASES = [Phase.explicit, Phase.reuse, Phase.generate, Phase.target, Phase.shrink]
settings.register_profile("default", max_examples=150, deadline=None, phases=_PHASES)
settings.register_profile("thorough", max_examples=5000, deadline=None, phases=_PHASES)
# Under CI=true the same examples every run: a run passes or fails on the code, never
# on the draw. Local runs keep drawing new examples (and `hrc-robot fuzz` and the
# thorough profile search further); what they find is pinned with @example.
settings.register_profile(
    "ci", max_examples=150, deadline=None, phases=_PHASES, derandomize=True, database=None
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci" if IN_CI else "default"))


@pytest.fixture
def gep_oracle_dir() -> Path:
    """The GEP reference outputs: shared/gep-oracle; skip without it, fail under CI=true."""
    d = shared_dir()
    if d is None or not (d / "gep-oracle").is_dir():
        msg = "shared/gep-oracle not found (set HRC_SHARED to the folder holding it)"
        if IN_CI:
            pytest.fail(f"CI=true: {msg}")
        pytest.skip(msg)
    return d / "gep-oracle"
