"""hrc.human.status_client: a status round trip against a tiny SubscriberTable server."""

from __future__ import annotations

import asyncio
import functools
import socket
import time
from collections.abc import Callable, Coroutine
from typing import Any

import pytest
from conftest import WAIT_S

from hrc.errors import TransportError
from hrc.human.config import NetworkConfig
from hrc.human.status_client import query_status, status_address
from hrc.human.subscriptions import SubscriberTable
from hrc.wire import ControlDatagram, Hello, Status, decode_datagram, encode_control


def run(fn: Callable[[], Coroutine[Any, Any, None]]) -> Callable[[], None]:
    """Run an async test in its own event loop, with a safety timeout."""

    @functools.wraps(fn)
    def wrapper() -> None:
        asyncio.run(asyncio.wait_for(fn(), 2 * WAIT_S))

    return wrapper


COUNTERS: dict[str, int | float | str | bool] = {"frames": 42, "rate_hz": 87.1, "mode": "sim"}


class Server(asyncio.DatagramProtocol):
    """UDP on 127.0.0.1 answering CONTROL with a SubscriberTable; can drop the first requests."""

    def __init__(self, drop_first: int = 0) -> None:
        self.table = SubscriberTable(
            0x1234,
            allow=["127.0.0.1/32", "::1"],
            lease_s=3.0,
            max_subscribers=4,
            hello=lambda ms: Hello(software="test", markers=(), lease_ms=ms),
            status=lambda: Status(uptime_s=3.5, counters=COUNTERS),
        )
        self.drop_first = drop_first
        self.received = 0
        self.transport: Any = None

    def connection_made(self, transport: Any) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.received += 1
        if self.received <= self.drop_first:
            return  # a lost request: the client must resend
        now = time.monotonic_ns()
        for reply, peer in self.table.handle(data, addr, now, now):
            self.transport.sendto(reply, peer)


async def serve(host: str = "127.0.0.1", **kw: Any) -> tuple[Any, Server]:
    loop = asyncio.get_running_loop()
    transport, proto = await loop.create_datagram_endpoint(
        lambda: Server(**kw), local_addr=(host, 0)
    )
    return transport, proto


@run
async def test_status_round_trip() -> None:
    transport, server = await serve()
    try:
        port = transport.get_extra_info("sockname")[1]
        status = await query_status("127.0.0.1", port, timeout_s=WAIT_S)
    finally:
        transport.close()
    assert status == Status(uptime_s=3.5, counters=COUNTERS)
    assert server.table.counters["rx_status_request"] == 1


@run
async def test_lost_requests_are_resent() -> None:
    transport, server = await serve(drop_first=2)
    try:
        port = transport.get_extra_info("sockname")[1]
        status = await query_status("localhost", port, timeout_s=WAIT_S, resend_s=0.05)
    finally:
        transport.close()
    assert status.uptime_s == 3.5
    # The two lost requests were resent (on a busy machine a resend may also cross
    # the answer to the third: more than three is fine, each one is answered).
    assert server.received >= 3
    assert server.table.counters["rx_status_request"] == server.received - 2


@run
async def test_ipv6() -> None:
    try:
        transport, _ = await serve("::1")
    except OSError:
        pytest.skip("no IPv6 loopback here")
    try:
        port = transport.get_extra_info("sockname")[1]
        status = await query_status("::1", port, timeout_s=WAIT_S)
    finally:
        transport.close()
    assert status.counters == COUNTERS


class Liar(asyncio.DatagramProtocol):
    """Answers every request with junk, then a non-status CONTROL, never a status."""

    requests = 0

    def connection_made(self, transport: Any) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.requests += 1
        self.transport.sendto(b"HR\x01\x02 not a datagram", addr)
        self.transport.sendto(encode_control(ControlDatagram(9, 0, Hello("x", ()))), addr)


@run
async def test_silent_or_lying_server_times_out() -> None:
    loop = asyncio.get_running_loop()
    transport, liar = await loop.create_datagram_endpoint(Liar, local_addr=("127.0.0.1", 0))
    try:
        port = transport.get_extra_info("sockname")[1]
        t0 = time.monotonic()
        with pytest.raises(TransportError, match=r"no status from 127\.0\.0\.1"):
            await query_status("127.0.0.1", port, timeout_s=0.3, resend_s=0.1)
        # The junk answers neither ended the wait early ...
        assert time.monotonic() - t0 >= 0.3 - 1e-3
        # ... nor extended it: one request, then one per resend_s until the timeout.
        assert 1 <= liar.requests <= 4
    finally:
        transport.close()


@run
async def test_reply_from_another_peer_is_ignored() -> None:
    # The request goes to a quiet socket; a status from a different port must not count.
    silent = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    silent.bind(("127.0.0.1", 0))
    other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    other.bind(("127.0.0.1", 0))
    silent.setblocking(False)
    try:
        port = silent.getsockname()[1]
        task = asyncio.ensure_future(query_status("127.0.0.1", port, timeout_s=WAIT_S))
        loop = asyncio.get_running_loop()
        data, client = await asyncio.wait_for(loop.sock_recvfrom(silent, 2048), WAIT_S)
        assert isinstance(decode_datagram(data), ControlDatagram)
        fake = encode_control(ControlDatagram(7, 0, Status(uptime_s=1.0)))
        other.sendto(fake, client)
        # Then the real answer, from the asked address: the client takes this one
        # (had it taken the other peer's, it would have returned before this came).
        real = encode_control(ControlDatagram(7, 1, Status(uptime_s=2.0)))
        silent.sendto(real, client)
        status = await task
        assert status.uptime_s == 2.0
    finally:
        silent.close()
        other.close()


@run
async def test_nothing_listening_fails_fast() -> None:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # now nothing listens there: the kernel answers ICMP port unreachable
    # It fails on the ICMP error, not at the (hour-long) timeout.
    with pytest.raises(TransportError, match=f"status request to 127.0.0.1:{port} failed"):
        await query_status("127.0.0.1", port, timeout_s=3600.0)


@run
async def test_unresolvable_host() -> None:
    with pytest.raises(TransportError, match="cannot resolve"):
        await query_status("no-such-host.invalid", 47700, timeout_s=0.5)


def test_status_address() -> None:
    assert status_address(NetworkConfig()) == ("127.0.0.1", 47700)
    assert status_address(NetworkConfig(bind_host="0.0.0.0", bind_port=5000)) == ("127.0.0.1", 5000)
    assert status_address(NetworkConfig(bind_host="::", allow=("::1",))) == ("::1", 47700)
    wide = NetworkConfig(bind_host="192.168.1.4", allow=("192.168.1.0/24",))
    assert status_address(wide) == ("192.168.1.4", 47700)
