"""Ask a running daemon for its counters: ``hrc-human status`` (SPEC.md 5.3, ``status``).

One CONTROL ``status_request`` from an ephemeral UDP socket of the target's
address family, resent every ``resend_s`` until a ``status`` arrives from that
very address or ``timeout_s`` passes. The socket is connected, so the kernel
drops datagrams from other peers and an ICMP "port unreachable" (nothing
listening) fails at once instead of waiting out the timeout. With a key
(``[security] key_file``) the request and the answer carry the keyed MAC: pass
the daemon's trailer (``hrc.security.client_trailer``), or the daemon drops the
request unanswered.
"""

from __future__ import annotations

import asyncio
import ipaddress
import secrets
import socket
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


class _StatusProtocol(asyncio.DatagramProtocol):
    def __init__(
        self, peer: tuple[Any, ...], result: asyncio.Future[Status], trailer: Trailer
    ) -> None:
        self.peer = peer
        self.result = result
        self.trailer = trailer

    def datagram_received(self, data: bytes, addr: tuple[Any, ...]) -> None:
        if self.result.done() or not _same_peer(addr, self.peer):
            return
        try:
            dgram = decode_datagram(data, self.trailer)
        except DecodeError:
            return  # a corrupt or foreign datagram: keep waiting for a good one
        if isinstance(dgram, ControlDatagram) and isinstance(dgram.message, Status):
            self.result.set_result(dgram.message)

    def error_received(self, exc: Exception) -> None:
        if not self.result.done():
            self.result.set_exception(
                TransportError(f"status request to {self.peer[0]}:{self.peer[1]} failed: {exc}")
            )


async def query_status(
    host: str,
    port: int,
    *,
    timeout_s: float = 1.0,
    resend_s: float = 0.25,
    trailer: Trailer = CRC32,
) -> Status:
    """The daemon's ``Status``; raises ``TransportError`` on timeout or a socket error.

    ``trailer`` seals the request and verifies the answer: the daemon's own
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
        transport, _ = await loop.create_datagram_endpoint(
            lambda: _StatusProtocol(peer, result, trailer), remote_addr=peer, family=family
        )
    except OSError as exc:
        raise TransportError(f"cannot open a UDP socket to {host}:{port}: {exc}") from exc
    # A random session per query: replies are matched by peer, not by session.
    session_id = secrets.randbits(32) | 1
    try:
        async with asyncio.timeout(timeout_s):
            seq = 0
            while True:
                request = ControlDatagram(session_id, seq, StatusRequest())
                transport.sendto(encode_control(request, trailer))
                done, _ = await asyncio.wait({result}, timeout=resend_s)
                if done:
                    return result.result()
                seq += 1
    except TimeoutError:
        raise TransportError(
            f"no status from {host}:{port} within {timeout_s:g} s (is hrc-human running,"
            " is this host in network.allow, and does this client use the daemon's key?)"
        ) from None
    finally:
        transport.close()


__all__ = ["query_status", "status_address"]
