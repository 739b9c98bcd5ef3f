"""The robot's side of the subscription (sans-IO): subscribe, renew, ping.

The robot asks for a lease and renews it well before it lapses (at a third of
the lease, so two renewals may be lost), pings for clock sync, and remembers
what the human daemon said in its hello. A ``stop`` from the human daemon ends
the lease; the next renewal subscribes again, so a restarted daemon is picked
up without any action.
"""

from __future__ import annotations

import secrets
from dataclasses import dataclass, field

from hrc.robot.clock_sync import ClockSync
from hrc.wire import (
    ControlDatagram,
    Hello,
    Ping,
    Pong,
    Stop,
    Subscribe,
    Unsubscribe,
    encode_control,
)
from hrc.wire.trailer import CRC32, Trailer


@dataclass
class SubscriptionClient:
    name: str = "hrc-robot"
    lease_ms: int = 3000
    ping_interval_ns: int = 1_000_000_000
    session_id: int = field(default_factory=lambda: secrets.randbits(32) | 1)
    clock: ClockSync = field(default_factory=ClockSync)
    #: Seals every subscribe/ping/unsubscribe (a MacTrailer when a key is set).
    trailer: Trailer = CRC32
    hello: Hello | None = None
    granted_ms: int = 0
    _seq: int = 0
    _next_renew: int = 0
    _next_ping: int = 0
    counters: dict[str, int] = field(
        default_factory=lambda: {"subscribes": 0, "hellos": 0, "stops": 0, "refused": 0}
    )

    def _control(self, msg: Subscribe | Ping | Unsubscribe) -> bytes:
        self._seq = (self._seq + 1) & 0xFFFFFFFF
        return encode_control(ControlDatagram(self.session_id, self._seq, msg), self.trailer)

    def due(self, now_ns: int) -> list[bytes]:
        """Datagrams to send to the human daemon now (renewal, clock ping)."""
        out: list[bytes] = []
        if now_ns >= self._next_renew:
            out.append(self._control(Subscribe(lease_ms=self.lease_ms, name=self.name)))
            self.counters["subscribes"] += 1
            # Renew at a third of what was granted (or asked, before any hello).
            lease = self.granted_ms or self.lease_ms
            self._next_renew = now_ns + max(lease, 30) * 1_000_000 // 3
        if self.hello is not None and now_ns >= self._next_ping:
            pid, t1 = self.clock.ping(now_ns)
            out.append(self._control(Ping(id=pid, t1_ns=t1)))
            self._next_ping = now_ns + self.ping_interval_ns
        return out

    def handle(self, dgram: ControlDatagram, recv_ns: int) -> None:
        msg = dgram.message
        if isinstance(msg, Hello):
            self.counters["hellos"] += 1
            self.hello = msg
            self.granted_ms = msg.lease_ms
            if msg.lease_ms == 0:
                self.counters["refused"] += 1
                self._next_renew = recv_ns + 1_000_000_000  # a full table: ask again later
            else:  # the daemon may grant less than asked: renew on its terms
                self._next_renew = min(self._next_renew, recv_ns + msg.lease_ms * 1_000_000 // 3)
        elif isinstance(msg, Pong):
            self.clock.pong(msg, recv_ns)
        elif isinstance(msg, Stop):
            self.counters["stops"] += 1
            self.hello = None
            self.granted_ms = 0
            self.clock.reset()
            self._next_renew = recv_ns + 500_000_000  # try again shortly

    def unsubscribe(self) -> bytes:
        return self._control(Unsubscribe())
