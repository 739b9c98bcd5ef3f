"""Answer CONTROL ``status_request`` on a daemon's UDP socket (sans-IO).

The robot daemon has no CONTROL server of its own (it is the human daemon's
client), so ``hrc-robot status`` asks it with the same ``status_request`` /
``status`` pair the human daemon answers (SPEC.md section 5.3), on the robot
daemon's bound port. Only loopback and the configured peers are answered, at
most ``max_per_s`` times a second, one datagram per request (a reply is bigger
than a request). The status is flattened to scalar counters
(``servo.lateness_us.p99``), ranked, and split into numbered parts when it does
not fit one CONTROL body (``hrc.wire.status_answers``); the client asks for the
other parts and puts them back together.
"""

from __future__ import annotations

import ipaddress
import math
import secrets
import time
from collections.abc import Callable, Iterable, Mapping
from typing import Any, Final

from hrc.errors import DecodeError
from hrc.security.replay import ReplayGuard
from hrc.wire import ControlDatagram, Status, StatusRequest, decode_datagram, encode_control
from hrc.wire.status_answers import StatusAnswers
from hrc.wire.trailer import CRC32, Trailer

Scalar = int | float | str | bool
#: Text counters are cut to this (the wire's strings hold 256 bytes).
MAX_TEXT: Final[int] = 200
_LOOPBACK: Final = (ipaddress.ip_network("127.0.0.0/8"), ipaddress.ip_network("::1/128"))


def flatten_status(status: Mapping[str, Any], prefix: str = "") -> dict[str, Scalar]:
    """Nested dicts become dotted keys; None and non-finite numbers are left out."""
    out: dict[str, Scalar] = {}
    for key, value in status.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten_status(value, f"{name}."))
        elif isinstance(value, bool | int | str):
            out[name] = value[:MAX_TEXT] if isinstance(value, str) else value
        elif isinstance(value, float):
            if math.isfinite(value):
                out[name] = round(value, 3)
        elif hasattr(value, "item"):  # numpy scalars
            out.update(flatten_status({key: value.item()}, prefix))
    return out


def _network(entry: str) -> ipaddress.IPv4Network | ipaddress.IPv6Network:
    return ipaddress.ip_network(entry, strict=False)


class StatusServer:
    """Decides whether a datagram is a status request to answer, and builds the answer."""

    def __init__(
        self,
        allow: Iterable[str] = (),
        *,
        max_per_s: float = 20.0,
        clock: Callable[[], float] = time.monotonic,
        trailer: Trailer = CRC32,
        replay: ReplayGuard | None = None,
    ) -> None:
        self.allow = (*_LOOPBACK, *(_network(a) for a in allow))
        self.max_per_s = max_per_s
        self.clock = clock
        # With a MAC: only key holders get an answer, and each request only once.
        self.trailer = trailer
        self.replay = replay
        self.started = clock()
        self.session_id = secrets.randbits(32) | 1
        self._seq = 0
        self._tokens = max_per_s
        self._last = self.started
        self.answers = StatusAnswers()
        self.counters: dict[str, int] = {"answered": 0, "rate_limited": 0, "refused": 0}

    def permitted(self, host: str) -> bool:
        try:
            ip = ipaddress.ip_address(host.split("%", 1)[0])
        except ValueError:
            return False
        if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
            ip = ip.ipv4_mapped
        return any(ip in net for net in self.allow)

    def _take_token(self) -> bool:
        now = self.clock()
        self._tokens = min(self.max_per_s, self._tokens + (now - self._last) * self.max_per_s)
        self._last = now
        if self._tokens < 1.0:
            return False
        self._tokens -= 1.0
        return True

    def answer(
        self, data: bytes, addr: tuple[Any, ...], status: Callable[[], Mapping[str, Any]]
    ) -> bytes | None:
        """The reply to send to ``addr``, or None: not ours to answer (the caller
        goes on with the datagram as before)."""
        if not self.permitted(str(addr[0])):
            return None
        try:
            dgram = decode_datagram(data, self.trailer)
        except DecodeError:
            return None
        if not (isinstance(dgram, ControlDatagram) and isinstance(dgram.message, StatusRequest)):
            return None
        if self.replay is not None and self.replay.check(
            str(addr[0]), dgram.session_id, data[3], dgram.seq
        ):
            self.counters["refused"] += 1
            return b""  # handled: a replayed request is not answered
        if not self._take_token():
            self.counters["rate_limited"] += 1
            return b""  # handled: a request, but not answered now
        now = self.clock()

        def snapshot() -> Status:
            counters = {**status(), "status_server": {**self.counters, **self.answers.counters}}
            return Status(uptime_s=max(0.0, now - self.started), counters=flatten_status(counters))

        seq = (self._seq + 1) & 0xFFFFFFFF
        try:
            part = self.answers.reply(dgram.message, now, snapshot)
            reply = encode_control(ControlDatagram(self.session_id, seq, part), self.trailer)
        except ValueError:  # a counter the codec refuses: counted, never a crash
            self.counters["invalid"] = self.counters.get("invalid", 0) + 1
            return b""
        self._seq = seq
        self.counters["answered"] += 1
        return reply


__all__ = ["MAX_TEXT", "StatusServer", "flatten_status"]
