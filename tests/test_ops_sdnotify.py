"""sd_notify without libsystemd, against sockets the tests create (path and abstract)."""

from __future__ import annotations

import asyncio
import os
import secrets
import socket
from collections.abc import Iterator
from pathlib import Path

import pytest
from conftest import async_wait_until
from hypothesis import given
from hypothesis import strategies as st

from hrc.ops.sdnotify import (
    Notifier,
    format_message,
    keepalive,
    notify,
    socket_address,
    watchdog_interval,
)


def parse(data: bytes) -> dict[str, str]:
    out: dict[str, str] = {}
    for line in data.decode().splitlines():
        key, _, value = line.partition("=")
        assert key not in out, f"duplicate key {key}"
        out[key] = value
    return out


def _recv(sock: socket.socket) -> dict[str, str]:
    """The next notification, already queued: an AF_UNIX datagram is in the receiver's
    queue when ``sendto`` returns, so nothing here waits for time to pass."""
    sock.setblocking(False)
    try:
        return parse(sock.recv(4096))
    except BlockingIOError:
        raise AssertionError("no notification was sent") from None


def _nothing_queued(sock: socket.socket) -> bool:
    sock.setblocking(False)
    try:
        sock.recv(4096)
    except BlockingIOError:
        return True
    return False


@pytest.fixture
def path_socket(tmp_path: Path) -> Iterator[tuple[socket.socket, str]]:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    path = str(tmp_path / "notify")
    sock.bind(path)
    yield sock, path
    sock.close()


@pytest.fixture
def abstract_socket() -> Iterator[tuple[socket.socket, str]]:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    name = f"hrc-test-{secrets.token_hex(6)}"
    sock.bind("\0" + name)
    yield sock, "@" + name
    sock.close()


def test_ready_status_stopping_to_a_path_socket(path_socket: tuple[socket.socket, str]) -> None:
    sock, path = path_socket
    n = Notifier.from_env({"NOTIFY_SOCKET": path})
    assert n.enabled
    assert n.ready("glove 87.0 Hz")
    assert _recv(sock) == {"READY": "1", "STATUS": "glove 87.0 Hz"}
    assert n.status("two\nlines")
    assert _recv(sock) == {"STATUS": "two lines"}
    assert n.stopping()
    assert _recv(sock) == {"STOPPING": "1", "STATUS": "stopping"}
    assert n.counters["sent"] == 3
    n.close()


def test_abstract_namespace(abstract_socket: tuple[socket.socket, str]) -> None:
    sock, name = abstract_socket
    assert notify({"READY": "1"}, {"NOTIFY_SOCKET": name})
    assert _recv(sock) == {"READY": "1"}


def test_outside_systemd_everything_is_a_no_op() -> None:
    n = Notifier.from_env({})
    assert not n.enabled
    assert not n.ready("x")
    assert not n.watchdog()
    n.tick(healthy=True, status=lambda: "x")
    assert n.counters == {"sent": 0, "send_errors": 0, "dropped": 0, "watchdog": 0}
    assert not notify({"READY": "1"}, {})


@pytest.mark.parametrize("raw", ["vsock:2:1234", "relative/path", "@", "/" + "x" * 200])
def test_unreachable_addresses_disable_notification(raw: str) -> None:
    with pytest.raises(ValueError, match="NOTIFY_SOCKET"):
        socket_address(raw)
    assert not Notifier.from_env({"NOTIFY_SOCKET": raw}).enabled


def test_a_vanished_socket_is_counted_not_raised(tmp_path: Path) -> None:
    n = Notifier.from_env({"NOTIFY_SOCKET": str(tmp_path / "gone")})
    assert not n.ready()
    assert not n.watchdog()
    assert n.counters["send_errors"] == 2
    assert n.counters["watchdog"] == 0


@pytest.mark.parametrize(
    ("env", "expected"),
    [
        ({}, None),
        ({"WATCHDOG_USEC": "3000000"}, 3.0),
        ({"WATCHDOG_USEC": "0"}, None),
        ({"WATCHDOG_USEC": "-5"}, None),
        ({"WATCHDOG_USEC": "abc"}, None),
        ({"WATCHDOG_USEC": "500000", "WATCHDOG_PID": str(os.getpid())}, 0.5),
        ({"WATCHDOG_USEC": "500000", "WATCHDOG_PID": str(os.getpid() + 1)}, None),
        ({"WATCHDOG_USEC": "500000", "WATCHDOG_PID": "x"}, None),
    ],
)
def test_watchdog_interval(env: dict[str, str], expected: float | None) -> None:
    assert watchdog_interval(env) == expected


def test_tick_feeds_the_watchdog_at_a_third_of_the_timeout(
    path_socket: tuple[socket.socket, str],
) -> None:
    sock, path = path_socket
    now = [100.0]
    n = Notifier(path, 3.0, clock=lambda: now[0])
    assert n.ping_period_s == pytest.approx(1.0)
    n.tick(healthy=True, status=lambda: "a")
    assert _recv(sock) == {"WATCHDOG": "1", "STATUS": "a"}
    now[0] += 0.5
    n.tick(healthy=True, status=lambda: "a")  # not due yet: nothing sent
    now[0] += 0.6
    n.tick(healthy=True, status=lambda: "a")
    assert _recv(sock) == {"WATCHDOG": "1"}  # STATUS unchanged and not due
    now[0] += 2.0
    n.tick(healthy=False, status=lambda: "servo stalled")
    assert _recv(sock) == {"STATUS": "servo stalled"}  # no WATCHDOG while unhealthy
    now[0] += 1.0
    n.tick(healthy=False, status=lambda: "servo stalled")
    assert _nothing_queued(sock)  # still unhealthy, STATUS unchanged: nothing to say
    assert n.counters["watchdog"] == 2


def test_keepalive_runs_on_the_event_loop(path_socket: tuple[socket.socket, str]) -> None:
    sock, path = path_socket
    n = Notifier(path, 0.06)

    async def main() -> None:
        task = asyncio.create_task(keepalive(n, lambda: "up"))
        await async_wait_until(lambda: n.counters["watchdog"] >= 3, what="3 WATCHDOG=1")
        task.cancel()

    asyncio.run(main())
    assert n.counters["watchdog"] >= 3
    first = _recv(sock)
    assert first == {"WATCHDOG": "1", "STATUS": "up"}


@given(st.text(max_size=600))
def test_status_is_always_one_line(text: str) -> None:
    msg = format_message({"STATUS": text})
    assert msg.endswith(b"\n")
    lines = msg.decode().splitlines()
    assert len(lines) == 1
    assert lines[0].startswith("STATUS=")
    assert len(lines[0]) <= len("STATUS=") + 400


@given(st.dictionaries(st.sampled_from(["READY", "STATUS", "WATCHDOG", "STOPPING"]), st.text()))
def test_every_field_parses_back(fields: dict[str, str]) -> None:
    got = parse(format_message(fields)) if fields else {}
    assert set(got) == set(fields)
    for key, value in fields.items():
        if key != "STATUS":
            assert got[key] == " ".join(value.splitlines())


def test_a_full_queue_drops_instead_of_blocking(path_socket: tuple[socket.socket, str]) -> None:
    _sock, path = path_socket  # never read: the kernel queue fills up
    n = Notifier(path, 1.0)
    for _ in range(2000):
        n.watchdog()
    assert n.counters["dropped"] > 0
    assert n.counters["sent"] + n.counters["dropped"] == 2000
