"""Ask a running daemon for its counters: ``hrc-human status`` (SPEC.md 5.3, ``status``).

One CONTROL ``status_request`` from an ephemeral UDP socket of the target's
address family, resent every ``resend_s`` until a ``status`` arrives from that
very address or ``timeout_s`` passes. The socket is connected, so the kernel
drops datagrams from other peers and an ICMP "port unreachable" (nothing
listening) fails at once instead of waiting out the timeout. With a key
(``[security] key_file``) the request and the answer carry the keyed MAC: pass
the daemon's trailer (``hrc.security.client_trailer``), or the daemon drops the
request unanswered.

An answer too big for one datagram comes in numbered parts: part 1 says how
many, and the client asks for each of the others (``status_request`` with
``answer`` and ``part``), resending for the ones still missing, and puts them
back together (``hrc.wire.status_parts``). If parts are still missing at the
timeout, ``query_status_answer`` returns what arrived with the missing part
numbers and ``query_status`` raises ``StatusIncompleteError``: counters are never
dropped silently.
"""

from __future__ import annotations

import asyncio
import ipaddress
import secrets
import socket
from dataclasses import dataclass
from typing import Any

from hrc.errors import DecodeError, TransportError
from hrc.human.config import NetworkConfig
from hrc.wire import (
    CRC32,
    ControlDatagram,
    Status,
    StatusRequest,
    Trailer,
    decode_datagram,
    encode_control,
)
from hrc.wire.status_parts import StatusAssembler


def status_address(network: NetworkConfig) -> tuple[str, int]:
    """Where to ask a daemon configured with ``network``: a wildcard bind is asked on loopback."""
    host = ipaddress.ip_address(network.bind_host)
    if host.is_unspecified:
        return ("::1" if host.version == 6 else "127.0.0.1"), network.bind_port
    return network.bind_host, network.bind_port


def _same_peer(a: tuple[Any, ...], b: tuple[Any, ...]) -> bool:
    try:
        return ipaddress.ip_address(a[0]) == ipaddress.ip_address(b[0]) and a[1] == b[1]
    except (ValueError, IndexError):
        return False


@dataclass(frozen=True, slots=True)
class StatusAnswer:
    """A daemon's answer: its counters (all parts joined, in rank order), how many
    parts it came in, and the parts that never arrived (``()``: complete)."""

    status: Status
    parts: int = 1
    missing: tuple[int, ...] = ()

    @property
    def complete(self) -> bool:
        return not self.missing


class StatusIncompleteError(TransportError):
    """Some parts of the answer never arrived; ``answer`` holds the ones that did."""

    def __init__(self, message: str, answer: StatusAnswer) -> None:
        super().__init__(message)
        self.answer = answer


class _StatusProtocol(asyncio.DatagramProtocol):
    def __init__(
        self, peer: tuple[Any, ...], result: asyncio.Future[Status], trailer: Trailer
    ) -> None:
        self.peer = peer
        self.result = result
        self.trailer = trailer
        self.assembler = StatusAssembler()
        #: Set when a new split answer starts: ask for its other parts now.
        self.started = asyncio.Event()
        self.parts = 1  # of the whole answer, once it is in

    def datagram_received(self, data: bytes, addr: tuple[Any, ...]) -> None:
        if self.result.done() or not _same_peer(addr, self.peer):
            return
        try:
            dgram = decode_datagram(data, self.trailer)
        except DecodeError:
            return  # a corrupt or foreign datagram: keep waiting for a good one
        if not (isinstance(dgram, ControlDatagram) and isinstance(dgram.message, Status)):
            return
        before = self.assembler.current
        whole = self.assembler.add(dgram.session_id, dgram.message)
        if whole is not None:
            self.parts = dgram.message.parts
            self.result.set_result(whole)
        elif self.assembler.current != before:
            self.started.set()

    def error_received(self, exc: Exception) -> None:
        if not self.result.done():
            self.result.set_exception(
                TransportError(f"status request to {self.peer[0]}:{self.peer[1]} failed: {exc}")
            )


async def query_status_answer(
    host: str,
    port: int,
    *,
    timeout_s: float = 1.0,
    resend_s: float = 0.25,
    trailer: Trailer = CRC32,
) -> StatusAnswer:
    """The daemon's whole answer, or as much of it as arrived within ``timeout_s``
    (``missing`` names the parts that did not); ``TransportError`` when no part
    arrived at all, or on a socket error.

    ``trailer`` seals the requests and verifies the answer: the daemon's own
    (a ``MacTrailer`` with its key), CRC-32 only for an insecure daemon.
    """
    loop = asyncio.get_running_loop()
    try:
        infos = await loop.getaddrinfo(host, port, type=socket.SOCK_DGRAM)
    except OSError as exc:
        raise TransportError(f"cannot resolve {host}:{port}: {exc}") from exc
    if not infos:
        raise TransportError(f"cannot resolve {host}:{port}")
    family, _, _, _, sockaddr = infos[0]
    peer = (str(sockaddr[0]), int(sockaddr[1]))
    result: asyncio.Future[Status] = loop.create_future()
    try:
        transport, proto = await loop.create_datagram_endpoint(
            lambda: _StatusProtocol(peer, result, trailer), remote_addr=peer, family=family
        )
    except OSError as exc:
        raise TransportError(f"cannot open a UDP socket to {host}:{port}: {exc}") from exc
    # A random session per query: replies are matched by peer, not by session.
    session_id = secrets.randbits(32) | 1
    seq = 0

    def ask() -> None:
        """A new answer, or each part of the current one still missing."""
        nonlocal seq
        current = proto.assembler.current
        wanted = (
            [StatusRequest(answer=current[1], part=k) for k in proto.assembler.missing()]
            if current is not None
            else [StatusRequest()]
        )
        for request in wanted:
            transport.sendto(encode_control(ControlDatagram(session_id, seq, request), trailer))
            seq = (seq + 1) & 0xFFFFFFFF

    try:
        async with asyncio.timeout(timeout_s):
            while True:
                ask()
                proto.started.clear()
                started = asyncio.ensure_future(proto.started.wait())
                waiters: set[asyncio.Future[Any]] = {result, started}
                try:
                    await asyncio.wait(
                        waiters, timeout=resend_s, return_when=asyncio.FIRST_COMPLETED
                    )
                finally:
                    started.cancel()
                if result.done():
                    return StatusAnswer(result.result(), parts=proto.parts)
    except TimeoutError:
        partial = proto.assembler.partial()
        if partial is None:
            raise TransportError(
                f"no status from {host}:{port} within {timeout_s:g} s (is hrc-human running,"
                " is this host in network.allow, and does this client use the daemon's key?)"
            ) from None
        return StatusAnswer(partial.status, parts=partial.parts, missing=partial.missing)
    finally:
        transport.close()


async def query_status(
    host: str,
    port: int,
    *,
    timeout_s: float = 1.0,
    resend_s: float = 0.25,
    trailer: Trailer = CRC32,
) -> Status:
    """The daemon's ``Status``, every part joined; ``TransportError`` on timeout or a
    socket error, ``StatusIncompleteError`` (a ``TransportError``) when parts are missing."""
    got = await query_status_answer(
        host, port, timeout_s=timeout_s, resend_s=resend_s, trailer=trailer
    )
    if got.missing:
        raise StatusIncompleteError(incomplete_message(host, port, got), got)
    return got.status


def incomplete_message(host: str, port: int, answer: StatusAnswer) -> str:
    """One line saying which parts of the answer never arrived."""
    missing = ", ".join(map(str, answer.missing))
    return (
        f"status from {host}:{port} incomplete: part(s) {missing} of {answer.parts} did not"
        f" arrive; {answer.status.counters.get('counters_omitted', 0)} counters missing"
        " (the ones that came are the highest-ranked)"
    )


__all__ = [
    "StatusAnswer",
    "StatusIncompleteError",
    "incomplete_message",
    "query_status",
    "query_status_answer",
    "status_address",
]
