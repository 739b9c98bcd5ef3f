"""CONTROL datagrams: a 16-byte header, a msgpack map, the trailer (SPEC.md section 4).

Every message type is a frozen dataclass; the body's ``"type"`` key selects it.
Decoding bounds the unpacker (sizes, lengths, nesting) and checks each field's
type, so hostile bodies raise ``DecodeError`` and nothing else.
"""

from __future__ import annotations

import dataclasses
import math
import struct
from dataclasses import dataclass, field
from typing import Any, ClassVar, Final, TypeAlias

import msgpack

from hrc.errors import DecodeError
from hrc.wire.constants import (
    CONTROL_HEADER_SIZE,
    CONTROL_MAX_BODY,
    MAGIC,
    TRAILER_SIZE,
    VERSION,
    Kind,
)
from hrc.wire.frame import check_header
from hrc.wire.nesting import nesting_depth
from hrc.wire.trailer import CRC32, Trailer

# magic, version, kind, flags, trailer kind, body length, session, sequence
_HEADER: Final = struct.Struct("<2sBBBBHII")
assert _HEADER.size == CONTROL_HEADER_SIZE

MAX_DEPTH: Final[int] = 4
_UNPACK_LIMITS: Final[dict[str, int]] = {
    "max_str_len": 256,
    "max_bin_len": 256,
    "max_array_len": 64,
    "max_map_len": 64,
    "max_ext_len": 0,
}

Scalar: TypeAlias = int | float | str | bool


@dataclass(frozen=True, slots=True)
class Subscribe:
    """Robot -> human: push FRAMEs to me until ``lease_ms`` passes; resend to renew."""

    TYPE: ClassVar[str] = "subscribe"
    lease_ms: int
    name: str = ""


@dataclass(frozen=True, slots=True)
class Unsubscribe:
    TYPE: ClassVar[str] = "unsubscribe"


@dataclass(frozen=True, slots=True)
class Hello:
    """Human -> robot on (re)subscription: what the FRAMEs carry."""

    TYPE: ClassVar[str] = "hello"
    software: str
    markers: tuple[str, ...]
    units: str = "mm"
    frame: str = "table"
    glove_profile: str = "thesis-nano-hc05"
    glove_rate_hz: float = 87.0
    mocap_source: str = ""
    mocap_rate_hz: float = 0.0
    lease_ms: int = 0


@dataclass(frozen=True, slots=True)
class Ping:
    """NTP-style clock probe; ``t1_ns`` is the sender's clock at sending."""

    TYPE: ClassVar[str] = "ping"
    id: int
    t1_ns: int


@dataclass(frozen=True, slots=True)
class Pong:
    """Reply to ``Ping``: t2 = receipt, t3 = reply, on the answering host's clock."""

    TYPE: ClassVar[str] = "pong"
    id: int
    t1_ns: int
    t2_ns: int
    t3_ns: int


#: The most parts one status answer may have (SPEC.md 5.3, ``status``).
STATUS_MAX_PARTS: Final[int] = 8


@dataclass(frozen=True, slots=True)
class StatusRequest:
    """Ask for a ``status``: a new answer (``answer`` 0), or part ``part`` of one."""

    TYPE: ClassVar[str] = "status_request"
    #: Left out of the body at their defaults: a plain request encodes as in v1.0.
    WIRE_OPTIONAL: ClassVar[frozenset[str]] = frozenset({"answer", "part"})
    answer: int = 0
    part: int = 1

    def __post_init__(self) -> None:
        if not 1 <= self.part <= STATUS_MAX_PARTS:
            raise ValueError(f"status_request.part must be 1..{STATUS_MAX_PARTS}, got {self.part}")


@dataclass(frozen=True, slots=True)
class Status:
    """Counters and rates; never secrets. One part of an answer (``part`` of ``parts``)."""

    TYPE: ClassVar[str] = "status"
    WIRE_OPTIONAL: ClassVar[frozenset[str]] = frozenset({"answer", "part", "parts", "total"})
    uptime_s: float
    counters: dict[str, Scalar] = field(default_factory=dict)
    answer: int = 0  # the answer's id, the same in all its parts (0: a one-part answer)
    part: int = 1
    parts: int = 1
    total: int = 0  # counters in the whole answer (0: not said)

    def __post_init__(self) -> None:
        if not 1 <= self.parts <= STATUS_MAX_PARTS:
            raise ValueError(f"status.parts must be 1..{STATUS_MAX_PARTS}, got {self.parts}")
        if not 1 <= self.part <= self.parts:
            raise ValueError(f"status.part must be 1..parts ({self.parts}), got {self.part}")


@dataclass(frozen=True, slots=True)
class Stop:
    """The sender is going away (or asks the peer to stop streaming to it)."""

    TYPE: ClassVar[str] = "stop"
    reason: str = ""


@dataclass(frozen=True, slots=True)
class Explanation:
    """Robot -> listeners: why the robot did what it did (docs/explanations.md).

    One decision or action of the robot daemon, small enough for one datagram:
    the symbolic part (parse, gesture and its recent probabilities, what the
    grammar predicts next, the action and why, alternatives rejected) and the
    haptic part (per-finger pressure in [0, 1] and its green-to-red colour).
    Senders cap the lists (``EXPLANATION_LIMITS``) and round the numbers.
    """

    TYPE: ClassVar[str] = "explanation"
    event: str
    t_s: float
    n: int
    decoder: str = ""
    gesture: str = ""
    prob: float = 0.0
    history: tuple[float, ...] = ()
    parse: tuple[str, ...] = ()
    next: dict[str, float] = field(default_factory=dict)
    action: str = ""
    reason: str = ""
    rejected: tuple[str, ...] = ()
    pressure: tuple[float, ...] = ()
    colour: tuple[str, ...] = ()


#: What a sender keeps so that an explanation fits one datagram (SPEC.md 5.3).
EXPLANATION_LIMITS: Final[dict[str, int]] = {
    "history": 24,
    "parse": 12,
    "next": 8,
    "rejected": 3,
    "pressure": 8,
    "colour": 8,
    "str_bytes": 96,
}


ControlMessage: TypeAlias = (
    Subscribe | Unsubscribe | Hello | Ping | Pong | StatusRequest | Status | Stop | Explanation
)
_TYPES: Final[dict[str, type[Any]]] = {
    c.TYPE: c
    for c in (Subscribe, Unsubscribe, Hello, Ping, Pong, StatusRequest, Status, Stop, Explanation)
}
_U64_MAX: Final = (1 << 64) - 1


@dataclass(frozen=True, slots=True)
class ControlDatagram:
    session_id: int
    seq: int
    message: ControlMessage


def _to_wire(value: Any) -> Any:
    if isinstance(value, tuple):
        return list(value)
    return value


def encode_control(dgram: ControlDatagram, trailer: Trailer = CRC32) -> bytes:
    """Serialise ``dgram``; raises ``ValueError`` for values that do not fit."""
    msg = dgram.message
    body_map: dict[str, Any] = {"type": msg.TYPE}
    optional: frozenset[str] = getattr(msg, "WIRE_OPTIONAL", frozenset())
    for f in dataclasses.fields(msg):
        value = getattr(msg, f.name)
        if f.name in optional and value == f.default:
            continue  # an optional field at its default stays off the wire
        if isinstance(value, float) and not math.isfinite(value):
            raise ValueError(f"{msg.TYPE}.{f.name} must be finite")
        if isinstance(value, tuple | dict) and not all(
            math.isfinite(v)
            for v in (value.values() if isinstance(value, dict) else value)
            if isinstance(v, float)
        ):
            raise ValueError(f"{msg.TYPE}.{f.name} must hold finite numbers")
        body_map[f.name] = _to_wire(value)
    try:
        body: bytes = msgpack.packb(body_map, use_bin_type=True)
    except (OverflowError, TypeError, ValueError) as exc:
        raise ValueError(f"control field cannot be encoded: {exc}") from exc
    if len(body) > CONTROL_MAX_BODY:
        raise ValueError(f"control body {len(body)} bytes > {CONTROL_MAX_BODY}")
    try:
        head = _HEADER.pack(
            MAGIC, VERSION, Kind.CONTROL, 0, trailer.kind, len(body), dgram.session_id, dgram.seq
        )
    except struct.error as exc:
        raise ValueError(f"control header field out of range: {exc}") from exc
    data = head + body
    return data + trailer.seal(data)


def _check_field(cls: type[Any], name: str, hint: str, value: Any) -> Any:
    where = f"{cls.TYPE}.{name}"
    if hint == "int":
        if type(value) is not int or not 0 <= value <= _U64_MAX:
            raise DecodeError("bad_field", f"{where} must be an unsigned 64-bit integer")
        return value
    if hint == "float":
        if type(value) not in (int, float) or not math.isfinite(value):
            raise DecodeError("bad_field", f"{where} must be a finite number")
        return float(value)
    if hint == "str":
        if type(value) is not str:
            raise DecodeError("bad_field", f"{where} must be a string")
        return value
    if hint == "tuple[str, ...]":
        if type(value) is not list or not all(type(v) is str for v in value):
            raise DecodeError("bad_field", f"{where} must be a list of strings")
        return tuple(value)
    if hint == "tuple[float, ...]":
        if type(value) is not list or not all(
            type(v) in (int, float) and math.isfinite(v) for v in value
        ):
            raise DecodeError("bad_field", f"{where} must be a list of finite numbers")
        return tuple(float(v) for v in value)
    if hint == "dict[str, float]":
        if type(value) is not dict or not all(
            type(k) is str and type(v) in (int, float) and math.isfinite(v)
            for k, v in value.items()
        ):
            raise DecodeError("bad_field", f"{where} must map strings to finite numbers")
        return {k: float(v) for k, v in value.items()}
    if hint == "dict[str, Scalar]":
        if type(value) is not dict or not all(
            type(k) is str and type(v) in (int, float, str, bool) for k, v in value.items()
        ):
            raise DecodeError("bad_field", f"{where} must map strings to scalars")
        # Senders refuse NaN/inf (encode_control); a received one is as bad as elsewhere.
        if not all(math.isfinite(v) for v in value.values() if type(v) is float):
            raise DecodeError("bad_field", f"{where} must hold finite numbers")
        return dict(value)
    raise AssertionError(f"unhandled field type {hint}")  # pragma: no cover


def _message_from_map(body: dict[Any, Any]) -> ControlMessage:
    kind = body.get("type")
    cls = _TYPES.get(kind) if isinstance(kind, str) else None
    if cls is None:
        raise DecodeError("bad_message_type", f"unknown control message type {kind!r}")
    kwargs: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        if f.name not in body:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise DecodeError("missing_field", f"{cls.TYPE}.{f.name} is required")
            continue
        kwargs[f.name] = _check_field(cls, f.name, str(f.type), body[f.name])
    # Unknown keys are ignored: a newer peer may add optional fields.
    try:
        msg: ControlMessage = cls(**kwargs)
    except ValueError as exc:  # a field in range alone but not with the others
        raise DecodeError("bad_field", str(exc)) from None
    return msg


def decode_control(data: bytes | memoryview, trailer: Trailer = CRC32) -> ControlDatagram:
    """Parse and validate a CONTROL datagram; any defect raises ``DecodeError``."""
    n = len(data)
    if n < CONTROL_HEADER_SIZE + TRAILER_SIZE:
        raise DecodeError("short", f"{n} bytes, a CONTROL is at least 24")
    check_header(data, Kind.CONTROL, trailer)
    _m, _v, _k, flags, _t, body_len, session_id, seq = _HEADER.unpack_from(data)
    if flags != 0:
        raise DecodeError("bad_flags", f"reserved flag bits set: 0x{flags:02x}")
    if body_len > CONTROL_MAX_BODY:
        raise DecodeError("oversized", f"body {body_len} bytes > {CONTROL_MAX_BODY}")
    expected = CONTROL_HEADER_SIZE + body_len + TRAILER_SIZE
    if n != expected:
        raise DecodeError("short" if n < expected else "long", f"{n} bytes, header says {expected}")
    view = memoryview(data)
    end = CONTROL_HEADER_SIZE + body_len
    if not trailer.verify(view[:end], view[end:]):
        raise DecodeError("bad_trailer", "integrity check failed")
    try:
        body = msgpack.unpackb(bytes(view[CONTROL_HEADER_SIZE:end]), raw=False, **_UNPACK_LIMITS)
    except Exception as exc:  # noqa: BLE001 - msgpack raises many types; all mean "bad body"
        raise DecodeError("bad_msgpack", f"{type(exc).__name__}: {exc}") from None
    if not isinstance(body, dict):
        raise DecodeError("bad_msgpack", "control body must be a map")
    if nesting_depth(body, MAX_DEPTH) > MAX_DEPTH:
        raise DecodeError("too_deep", f"control body nests deeper than {MAX_DEPTH}")
    return ControlDatagram(session_id=session_id, seq=seq, message=_message_from_map(body))


__all__ = [
    "EXPLANATION_LIMITS",
    "STATUS_MAX_PARTS",
    "ControlDatagram",
    "ControlMessage",
    "Explanation",
    "Hello",
    "Ping",
    "Pong",
    "Status",
    "StatusRequest",
    "Stop",
    "Subscribe",
    "Unsubscribe",
    "decode_control",
    "encode_control",
]
