"""Ask a peer daemon over the wire protocol: status, and clock pings (for doctor).

Pings are CONTROL ``ping`` datagrams the human daemon answers with ``pong``
(any host on its allowlist, no subscription needed); ``ClockSync`` turns them
into an offset between the two hosts' monotonic clocks and a round-trip time.
With a key set, pings and pongs carry the keyed MAC (``trailer``).
"""

from __future__ import annotations

import asyncio
import secrets
import socket
import time
from typing import Any

from hrc.errors import DecodeError, TransportError
from hrc.robot.clock_sync import ClockSample, ClockSync
from hrc.wire import CRC32, ControlDatagram, Ping, Pong, Trailer, decode_datagram, encode_control


class _PongProtocol(asyncio.DatagramProtocol):
    def __init__(self, sync: ClockSync, samples: list[ClockSample], trailer: Trailer) -> None:
        self.sync = sync
        self.samples = samples
        self.trailer = trailer

    def datagram_received(self, data: bytes, addr: tuple[Any, ...]) -> None:
        t4 = time.monotonic_ns()
        try:
            d = decode_datagram(data, self.trailer)
        except DecodeError:
            return
        if isinstance(d, ControlDatagram) and isinstance(d.message, Pong):
            s = self.sync.pong(d.message, t4)
            if s is not None:
                self.samples.append(s)


async def ping(
    host: str,
    port: int,
    *,
    count: int = 8,
    interval_s: float = 0.05,
    timeout_s: float = 1.0,
    trailer: Trailer = CRC32,
) -> list[ClockSample]:
    """Up to ``count`` clock samples; raises ``TransportError`` when none came back.

    ``trailer``: the peer's (a ``MacTrailer`` when it has a key), or no pongs come back.
    """
    loop = asyncio.get_running_loop()
    sync = ClockSync(window=count)
    samples: list[ClockSample] = []
    try:
        transport, _ = await loop.create_datagram_endpoint(
            lambda: _PongProtocol(sync, samples, trailer),
            remote_addr=(host, port),
            family=socket.AF_INET if ":" not in host else socket.AF_INET6,
        )
    except OSError as exc:
        raise TransportError(f"cannot open a UDP socket to {host}:{port}: {exc}") from exc
    session = secrets.randbits(32) | 1
    try:
        for seq in range(count):
            pid, t1 = sync.ping(time.monotonic_ns())
            ping_dgram = ControlDatagram(session, seq, Ping(id=pid, t1_ns=t1))
            transport.sendto(encode_control(ping_dgram, trailer))
            await asyncio.sleep(interval_s)
        deadline = loop.time() + timeout_s
        while len(samples) < count and loop.time() < deadline:
            await asyncio.sleep(0.01)
    finally:
        transport.close()
    if not samples:
        raise TransportError(f"no pong from {host}:{port} within {timeout_s:g} s")
    return samples


__all__ = ["ping"]
