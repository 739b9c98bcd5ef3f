"""An asyncio UDP relay that puts a ``FaultModel`` between two real daemons.

The robot daemon is pointed at the relay's front address instead of the human
daemon; the relay forwards robot -> human through its back socket (the human
daemon sees the relay as its subscriber) and human -> robot back through the
front socket, so the robot's receiver sees every datagram coming from the
address it expects. Each direction has its own model, spec and counters.
One client at a time: the latest robot address seen gets the downstream.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable

from hrc.errors import TransportError
from hrc.faults.model import FaultModel, FaultSpec

Addr = tuple[str, int]


class _Endpoint(asyncio.DatagramProtocol):
    def __init__(self, on_datagram: Callable[[bytes, Addr], None]) -> None:
        self.on_datagram = on_datagram
        self.errors = 0

    def datagram_received(self, data: bytes, addr: Addr) -> None:
        self.on_datagram(data, addr)

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable: the peer is gone (a restart); datagrams are lost.
        self.errors += 1


class _Direction:
    """One direction: a model and the timer that releases its datagrams."""

    def __init__(self, model: FaultModel, send: Callable[[bytes], None]) -> None:
        self.model = model
        self.send = send
        self._timer: asyncio.TimerHandle | None = None
        self._timer_due: int | None = None

    def push(self, data: bytes) -> None:
        now = time.monotonic_ns()
        self.model.push(data, now)
        self.release(now)

    def release(self, now: int | None = None) -> None:
        now = time.monotonic_ns() if now is None else now
        self._timer, self._timer_due = None, None
        for d in self.model.pop_due(now):
            self.send(d)
        self._arm(now)

    def _arm(self, now: int) -> None:
        due = self.model.next_due_ns()
        if due is None or (self._timer_due is not None and self._timer_due <= due):
            return
        if self._timer is not None:
            self._timer.cancel()
        loop = asyncio.get_running_loop()
        self._timer = loop.call_later(max(0.0, (due - now) / 1e9), self.release)
        self._timer_due = due

    def close(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None


class FaultRelay:
    """``async with FaultRelay(upstream, down=FaultSpec(loss=0.2)) as relay:`` then
    point the robot at ``relay.address``."""

    def __init__(
        self,
        upstream: Addr,
        *,
        down: FaultSpec | None = None,
        up: FaultSpec | None = None,
        seed: int = 0,
        bind: Addr = ("127.0.0.1", 0),
    ) -> None:
        self.upstream = upstream
        self.bind = bind
        self.down_model = FaultModel(down, seed)
        self.up_model = FaultModel(up, seed + 1)
        self.client: Addr | None = None
        self.address: Addr = bind
        self._front: asyncio.DatagramTransport | None = None
        self._back: asyncio.DatagramTransport | None = None
        self._front_ep: _Endpoint | None = None
        self._back_ep: _Endpoint | None = None
        self._down = _Direction(self.down_model, self._send_down)
        self._up = _Direction(self.up_model, self._send_up)

    # -- the two sockets ------------------------------------------------------------

    def _send_down(self, data: bytes) -> None:
        if self._front is not None and self.client is not None:
            self._front.sendto(data, self.client)

    def _send_up(self, data: bytes) -> None:
        if self._back is not None:
            self._back.sendto(data, self.upstream)

    def _from_client(self, data: bytes, addr: Addr) -> None:
        self.client = addr
        self._up.push(data)

    def _from_upstream(self, data: bytes, addr: Addr) -> None:
        if addr[:2] == self.upstream:
            self._down.push(data)

    # -- control ----------------------------------------------------------------------

    def set_faults(self, down: FaultSpec | None = None, up: FaultSpec | None = None) -> None:
        """Change the faults from now on (datagrams already held keep their times)."""
        if down is not None:
            self.down_model.spec = down
        if up is not None:
            self.up_model.spec = up

    def blackout(self, seconds: float, *, both: bool = True) -> None:
        """Drop everything downstream (and upstream, with ``both``) for ``seconds``."""
        now = time.monotonic_ns()
        end = now + round(seconds * 1e9)
        self.down_model.blackout(now, end)
        if both:
            self.up_model.blackout(now, end)

    @property
    def counters(self) -> dict[str, dict[str, int]]:
        return {"down": dict(self.down_model.counters), "up": dict(self.up_model.counters)}

    # -- life cycle -------------------------------------------------------------------

    async def start(self) -> Addr:
        loop = asyncio.get_running_loop()
        try:
            front, fep = await loop.create_datagram_endpoint(
                lambda: _Endpoint(self._from_client), local_addr=self.bind
            )
            back, bep = await loop.create_datagram_endpoint(
                lambda: _Endpoint(self._from_upstream), local_addr=(self.bind[0], 0)
            )
        except OSError as exc:
            raise TransportError(f"fault relay cannot bind {self.bind}: {exc}") from exc
        self._front, self._back, self._front_ep, self._back_ep = front, back, fep, bep
        self.address = front.get_extra_info("sockname")[:2]
        return self.address

    def close(self) -> None:
        self._down.close()
        self._up.close()
        for t in (self._front, self._back):
            if t is not None:
                t.close()
        self._front = self._back = None

    async def __aenter__(self) -> FaultRelay:
        await self.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        self.close()
