"""Answer CONTROL ``status_request`` on a daemon's UDP socket (sans-IO).

The robot daemon has no CONTROL server of its own (it is the human daemon's
client), so ``hrc-robot status`` asks it with the same ``status_request`` /
``status`` pair the human daemon answers (SPEC.md section 5.3), on the robot
daemon's bound port. Only loopback and the configured peers are answered, at
most ``max_per_s`` times a second (a reply is bigger than a request). The
status is flattened to scalar counters (``servo.lateness_us.p99``) and trimmed
to fit one CONTROL body; ``truncated`` says when keys were left out.
"""

from __future__ import annotations

import ipaddress
import math
import secrets
import time
from collections.abc import Callable, Iterable, Mapping
from typing import Any, Final

import msgpack

from hrc.errors import DecodeError
from hrc.security.replay import ReplayGuard
from hrc.wire import ControlDatagram, Status, StatusRequest, decode_datagram, encode_control
from hrc.wire.constants import CONTROL_MAX_BODY
from hrc.wire.trailer import CRC32, Trailer

Scalar = int | float | str | bool
#: The wire's limits on a status body (hrc.wire.control): 64 map entries, 256-byte strings.
MAX_COUNTERS: Final[int] = 60
MAX_TEXT: Final[int] = 200
# {"type": "status", "uptime_s": f64, "counters": {map32 header}, "truncated": true}
_ENVELOPE: Final[int] = 64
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


def fit_status(counters: Mapping[str, Scalar], uptime_s: float) -> Status:
    """A ``Status`` that encodes within one CONTROL body: keys dropped from the end."""
    items = list(counters.items())[:MAX_COUNTERS]
    # Each entry's msgpack size is additive; the envelope (type, uptime, map header,
    # "truncated") is bounded by _ENVELOPE. One encode at the end checks the sum.
    budget = CONTROL_MAX_BODY - _ENVELOPE
    kept: list[tuple[str, Scalar]] = []
    for k, v in items:
        size = len(msgpack.packb(k, use_bin_type=True)) + len(msgpack.packb(v, use_bin_type=True))
        if size > budget:
            break
        budget -= size
        kept.append((k, v))
    while True:
        body = dict(kept)
        if len(kept) < len(counters):
            body["truncated"] = True
        st = Status(uptime_s=max(0.0, uptime_s), counters=body)
        try:
            encode_control(ControlDatagram(1, 0, st))
        except ValueError:  # pragma: no cover - the budget above is conservative
            if not kept:
                raise
            kept.pop()
            continue
        return st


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
        counters = flatten_status({**status(), "status_server": dict(self.counters)})
        st = fit_status(counters, self.clock() - self.started)
        self._seq = (self._seq + 1) & 0xFFFFFFFF
        self.counters["answered"] += 1
        return encode_control(ControlDatagram(self.session_id, self._seq, st), self.trailer)


__all__ = ["MAX_COUNTERS", "StatusServer", "fit_status", "flatten_status"]
