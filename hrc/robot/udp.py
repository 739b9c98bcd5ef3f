"""The robot side's UDP adapter: datagrams, stamped on arrival, to a handler."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable

DatagramHandler = Callable[[bytes, tuple[str, int], int], None]


class StampedDatagrams(asyncio.DatagramProtocol):
    """Calls ``handler(data, addr, recv_ns)`` with this host's monotonic arrival time."""

    def __init__(self, handler: DatagramHandler) -> None:
        self.handler = handler

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.handler(data, addr, time.monotonic_ns())
