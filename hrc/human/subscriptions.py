"""Who gets FRAMEs: the human daemon's lease table, sans-IO (SPEC.md sections 5-6).

``SubscriberTable.handle`` takes one received datagram and returns the replies
to send; ``targets`` returns the live subscribers for the next FRAME. No
sockets, no asyncio, no clock: the caller passes ``now_ns`` (its monotonic
clock), so leases, renewals and expiry are tested with a fake clock.

Policy, beyond the spec's letter:

* Datagrams from outside the allowlist are dropped before they are decoded:
  a stranger gets no reply (no amplification) and costs no msgpack parsing.
* A ``subscribe`` always gets a ``hello`` whose ``lease_ms`` is the grant:
  the request capped at the configured lease, or 0 when ``lease_ms`` was 0
  (which ends the lease) or when the table is full (a refusal; the robot
  retries with its next renewal).
* With a MAC trailer (``trailer``), a datagram that does not verify is
  dropped unanswered like a stranger's, and ``replay`` drops verified ones
  seen before (docs/security.md).
* Replies are checked with the reference decoder before they are sent. A
  ``status`` is ranked and, when its counters exceed one CONTROL body (64 map
  pairs, 1024 bytes), split into numbered parts, one datagram per request
  (``hrc.wire.status_answers``, SPEC.md 5.3).
"""

from __future__ import annotations

import ipaddress
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Final, TypeAlias

from hrc.errors import DecodeError
from hrc.security.replay import ReplayGuard
from hrc.wire import (
    ControlDatagram,
    ControlMessage,
    FrameDatagram,
    Hello,
    Ping,
    Pong,
    Status,
    StatusRequest,
    Stop,
    Subscribe,
    Unsubscribe,
    decode_control,
    decode_datagram,
    encode_control,
)
from hrc.wire.status_answers import StatusAnswers
from hrc.wire.trailer import CRC32, Trailer

Addr: TypeAlias = tuple[str, int]
Network: TypeAlias = ipaddress.IPv4Network | ipaddress.IPv6Network

_SEQ_MOD: Final = 1 << 32


def parse_allowlist(allow: Sequence[str]) -> tuple[Network, ...]:
    """IP addresses and CIDR networks; raises ``ValueError`` naming the bad entry."""
    nets: list[Network] = []
    for entry in allow:
        try:
            nets.append(ipaddress.ip_network(entry.strip(), strict=True))
        except ValueError as exc:
            raise ValueError(f"{entry!r} is not an IP address or CIDR network ({exc})") from None
    return tuple(nets)


def allowed(host: str, nets: Sequence[Network]) -> bool:
    """Is ``host`` (an IP literal, possibly IPv4-mapped IPv6) inside one of ``nets``?"""
    try:
        ip = ipaddress.ip_address(host)
    except ValueError:
        return False
    candidates: list[ipaddress.IPv4Address | ipaddress.IPv6Address] = [ip]
    if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
        candidates.append(ip.ipv4_mapped)  # a dual-stack socket reports IPv4 peers so
    return any(c.version == n.version and c in n for c in candidates for n in nets)


@dataclass(frozen=True, slots=True)
class Subscriber:
    """One lease: FRAMEs go to ``addr`` until ``expires_ns``."""

    addr: Addr
    name: str
    session_id: int  # the robot's session (a change means it restarted)
    lease_ms: int  # as granted
    since_ns: int  # when this subscriber first subscribed
    expires_ns: int


class SubscriberTable:
    """The lease table and the CONTROL replies of the human daemon.

    ``hello(lease_ms)`` builds the ``hello`` for a grant; ``status()`` the
    ``status`` reply. Both are called only when such a reply is due.
    """

    def __init__(
        self,
        session_id: int,
        *,
        allow: Sequence[str],
        lease_s: float,
        max_subscribers: int,
        hello: Callable[[int], Hello],
        status: Callable[[], Status],
        trailer: Trailer = CRC32,
        replay: ReplayGuard | None = None,
    ) -> None:
        if not 0 < session_id < _SEQ_MOD:
            raise ValueError(f"session_id must be a non-zero u32, got {session_id}")
        if not lease_s > 0:
            raise ValueError(f"lease_s must be positive, got {lease_s}")
        if max_subscribers < 1:
            raise ValueError(f"max_subscribers must be >= 1, got {max_subscribers}")
        self.session_id = session_id
        self._nets = parse_allowlist(allow)
        self._max_lease_ms = max(1, round(lease_s * 1000))
        self._max = max_subscribers
        self._hello = hello
        self._status = status
        # With a MAC trailer, only key holders can subscribe, stop or ask for status,
        # and a verified request replayed later is dropped (drop_replay).
        self.trailer = trailer
        self.replay = replay
        self._seq = 0
        self._subs: dict[Addr, Subscriber] = {}
        self._counts: Counter[str] = Counter()
        self._answers = StatusAnswers()

    # -- queries -----------------------------------------------------------------

    @property
    def counters(self) -> dict[str, int]:
        """Every event counted so far, plus the ``subscribers`` gauge."""
        out = dict(self._counts)
        out["subscribers"] = len(self._subs)
        # status answers: new, split (in parts), parts (served again), expired
        out.update({f"status_{k}": v for k, v in self._answers.counters.items()})
        return out

    @property
    def subscribers(self) -> tuple[Subscriber, ...]:
        """The table as it stands (leases lapse only in ``targets``)."""
        return tuple(self._subs.values())

    def targets(self, now_ns: int) -> list[Addr]:
        """Drop lapsed leases, then the addresses that get the next FRAME."""
        lapsed = [a for a, s in self._subs.items() if now_ns >= s.expires_ns]
        for a in lapsed:
            del self._subs[a]
        self._counts["expired"] += len(lapsed)
        return list(self._subs)

    # -- input -------------------------------------------------------------------

    def handle(
        self, data: bytes, addr: Addr, now_ns: int, recv_ns: int
    ) -> list[tuple[bytes, Addr]]:
        """One received datagram; returns the replies ``(bytes, addr)`` to send.

        ``recv_ns`` is when it arrived (a pong's t2, the lease's start) and
        ``now_ns`` is now (a pong's t3), both on the monotonic clock.
        """
        peer: Addr = (addr[0], addr[1])
        self._counts["rx"] += 1
        if not allowed(peer[0], self._nets):
            self._counts["rx_denied"] += 1
            return []
        try:
            dgram = decode_datagram(data, self.trailer)
        except DecodeError as exc:
            self._counts[f"rx_bad_{exc.reason}"] += 1
            return []
        if self.replay is not None and self.replay.check(
            peer[0], dgram.session_id, data[3], dgram.seq
        ):
            self._counts["drop_replay"] += 1
            return []
        if isinstance(dgram, FrameDatagram):
            self._counts["rx_frame"] += 1  # the human side sends FRAMEs, never takes them
            return []
        return self._on_control(dgram, peer, now_ns, recv_ns)

    def _on_control(
        self, dgram: ControlDatagram, peer: Addr, now_ns: int, recv_ns: int
    ) -> list[tuple[bytes, Addr]]:
        msg = dgram.message
        if isinstance(msg, Subscribe):
            return self._subscribe(msg, dgram.session_id, peer, now_ns, recv_ns)
        if isinstance(msg, Unsubscribe | Stop):
            self._counts["rx_stop" if isinstance(msg, Stop) else "rx_unsubscribe"] += 1
            self._remove(peer)
            return []
        if isinstance(msg, Ping):
            self._counts["rx_ping"] += 1
            pong = Pong(id=msg.id, t1_ns=msg.t1_ns, t2_ns=recv_ns, t3_ns=now_ns)
            return self._reply(pong, peer)
        if isinstance(msg, StatusRequest):
            self._counts["rx_status_request"] += 1
            return self._status_reply(msg, peer, now_ns)
        # hello, pong, status: answers to requests this side never sends.
        self._counts[f"rx_unexpected_{msg.TYPE}"] += 1
        return []

    def _subscribe(
        self, msg: Subscribe, session_id: int, peer: Addr, now_ns: int, recv_ns: int
    ) -> list[tuple[bytes, Addr]]:
        self._counts["rx_subscribe"] += 1
        self.targets(now_ns)  # a lapsed lease neither holds a place nor is "renewed"
        old = self._subs.get(peer)
        grant = min(msg.lease_ms, self._max_lease_ms)
        if grant == 0:
            self._remove(peer)
        elif old is None and len(self._subs) >= self._max:
            self._counts["refused_full"] += 1
            grant = 0
        else:
            self._counts["renewed" if old is not None else "subscribed"] += 1
            self._subs[peer] = Subscriber(
                addr=peer,
                name=msg.name,
                session_id=session_id,
                lease_ms=grant,
                since_ns=old.since_ns if old is not None else recv_ns,
                expires_ns=recv_ns + grant * 1_000_000,
            )
        return self._reply(self._hello(grant), peer)

    def _remove(self, peer: Addr) -> None:
        if self._subs.pop(peer, None) is not None:
            self._counts["unsubscribed"] += 1

    # -- output ------------------------------------------------------------------

    def stop_datagrams(self, reason: str) -> list[tuple[bytes, Addr]]:
        """A ``stop`` for every subscriber, for shutdown; the table is emptied."""
        out: list[tuple[bytes, Addr]] = []
        for peer in list(self._subs):
            out.extend(self._reply(Stop(reason=reason), peer))
        self._subs.clear()
        return out

    def _encode(self, msg: ControlMessage) -> bytes | None:
        """The datagram, or None when a conforming receiver would reject it."""
        try:
            data = encode_control(ControlDatagram(self.session_id, self._seq, msg), self.trailer)
            decode_control(data, self.trailer)
        except (ValueError, DecodeError):
            return None
        return data

    def _reply(self, msg: ControlMessage, peer: Addr) -> list[tuple[bytes, Addr]]:
        data = self._encode(msg)
        if data is None:
            self._counts[f"tx_invalid_{msg.TYPE}"] += 1
            return []
        self._seq = (self._seq + 1) % _SEQ_MOD
        self._counts[f"tx_{msg.TYPE}"] += 1
        return [(data, peer)]

    def _status_reply(
        self, request: StatusRequest, peer: Addr, now_ns: int
    ) -> list[tuple[bytes, Addr]]:
        try:
            part = self._answers.reply(request, now_ns / 1e9, self._status)
        except ValueError:  # counters that cannot be split (a NaN uptime, ...)
            self._counts["tx_invalid_status"] += 1
            return []
        return self._reply(part, peer)


__all__ = ["Addr", "Subscriber", "SubscriberTable", "allowed", "parse_allowlist"]
