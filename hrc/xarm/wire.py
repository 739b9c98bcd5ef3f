"""The xArm controller's wire formats, sans-IO (what xarm-python-sdk 1.18 speaks).

Control port (TCP 502): Modbus-TCP-like frames. A request is a big-endian
header ``transaction id (u16), protocol id (u16), length (u16)`` where length
counts the bytes after it, then the function code byte and its payload
(integers big-endian, floats little-endian). A private-protocol reply echoes
transaction and protocol id, then ``length, function code, status byte,
payload``; the SDK reads ``length - 2`` payload bytes after the status byte.

Report ports (TCP 30001 normal, 30002 rich, 30003 real-time): a stream of
packets, each starting with its total length as a big-endian u32; every packet
of one connection has the same length, and the SDK takes the first one's length
as the length of all the others.
"""

from __future__ import annotations

import struct
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import Enum

from hrc.errors import DecodeError

HEADER = struct.Struct(">HHH")
HEADER_LEN = HEADER.size

PROTOCOL_STANDARD = 0  # plain Modbus TCP (register access; not used by our sequence)
PROTOCOL_HEARTBEAT = 1  # the SDK's optional heartbeat frame
PROTOCOL_PRIVATE = 2  # UFactory's private protocol
PROTOCOL_PRIVATE_V3 = 3  # the same, which the SDK switches to for firmware >= 1.8.6
PROTOCOLS = frozenset(
    {PROTOCOL_STANDARD, PROTOCOL_HEARTBEAT, PROTOCOL_PRIVATE, PROTOCOL_PRIVATE_V3}
)

# The SDK's receive buffer is 1024 bytes and no request it builds comes close.
MAX_LENGTH = 1024

# Status byte bits of a private reply (xarm/core/wrapper/uxbus_cmd_tcp.py).
STATUS_INVALID = 0x08
STATUS_NOT_READY = 0x10
STATUS_WARN = 0x20
STATUS_ERROR = 0x40

_F32 = struct.Struct("<f")


@dataclass(frozen=True)
class Request:
    """One control-port request: header fields, function code, payload bytes."""

    trans_id: int
    protocol: int
    code: int
    payload: bytes


@dataclass
class RequestFramer:
    """Bytes in, ``Request`` objects out, for one control connection.

    A header whose protocol id is unknown or whose length is 0 or over
    ``MAX_LENGTH`` cannot start a frame: the framer drops one byte and looks
    again (resync), counting the reason in ``errors``. A partial frame waits
    for more bytes; ``clear()`` forgets it (on reconnect).
    """

    errors: Counter[str] = field(default_factory=Counter)
    last_error: DecodeError | None = None
    _buf: bytearray = field(default_factory=bytearray)

    def feed(self, data: bytes) -> list[Request]:
        self._buf += data
        out: list[Request] = []
        while len(self._buf) >= HEADER_LEN:
            trans_id, protocol, length = HEADER.unpack_from(self._buf)
            if protocol not in PROTOCOLS or not 0 < length <= MAX_LENGTH:
                self._reject(
                    "bad_protocol" if protocol not in PROTOCOLS else "bad_length",
                    f"protocol {protocol}, length {length}",
                )
                del self._buf[0]
                continue
            end = HEADER_LEN + length
            if len(self._buf) < end:
                break
            code = self._buf[HEADER_LEN]
            payload = bytes(self._buf[HEADER_LEN + 1 : end])
            del self._buf[:end]
            out.append(Request(trans_id, protocol, code, payload))
        return out

    @property
    def pending(self) -> int:
        """Bytes held back waiting for the rest of a frame."""
        return len(self._buf)

    def clear(self) -> None:
        self._buf.clear()

    def _reject(self, reason: str, detail: str) -> None:
        self.errors[reason] += 1
        self.last_error = DecodeError(reason, detail)


def encode_request(trans_id: int, protocol: int, code: int, payload: bytes = b"") -> bytes:
    """A request as the SDK sends it (for tests and tools)."""
    return HEADER.pack(trans_id, protocol, len(payload) + 1) + bytes([code]) + payload


def encode_reply(req: Request, status: int, payload: bytes = b"") -> bytes:
    """A private-protocol reply: echo header, function code, status, payload."""
    return (
        HEADER.pack(req.trans_id, req.protocol, len(payload) + 2)
        + bytes([req.code, status & 0xFF])
        + payload
    )


def encode_modbus_exception(req: Request, exception_code: int = 0x01) -> bytes:
    """A standard Modbus TCP exception reply (``0x01``: illegal function).

    In standard Modbus the byte after the header is the unit id and the payload
    starts with the function code, so the reply is ``unit, fc | 0x80, code``.
    """
    fc = req.payload[0] if req.payload else 0
    body = bytes([req.code, (fc | 0x80) & 0xFF, exception_code & 0xFF])
    return HEADER.pack(req.trans_id, req.protocol, len(body)) + body


def decode_reply(data: bytes) -> tuple[int, int, int, int, bytes]:
    """``(trans_id, protocol, code, status, payload)`` of one whole reply."""
    if len(data) < HEADER_LEN + 2:
        raise DecodeError("short", f"{len(data)} bytes, a reply has at least {HEADER_LEN + 2}")
    trans_id, protocol, length = HEADER.unpack_from(data)
    if length < 2 or len(data) != HEADER_LEN + length:
        raise DecodeError("bad_length", f"length field {length}, {len(data)} bytes")
    return trans_id, protocol, data[6], data[7], bytes(data[8:])


# --- payload helpers -------------------------------------------------------


def f32_values(payload: bytes, offset: int = 0, n: int | None = None) -> tuple[float, ...]:
    """Little-endian float32 values from ``payload[offset:]`` (all whole ones by default)."""
    avail = (len(payload) - offset) // 4
    count = avail if n is None else n
    if count < 0 or count > avail:
        raise DecodeError("short", f"need {count} float32 at {offset}, have {len(payload)} bytes")
    return struct.unpack_from(f"<{count}f", payload, offset)


def pack_f32(values: Sequence[float]) -> bytes:
    return struct.pack(f"<{len(values)}f", *values)


def f32_round(x: float) -> float:
    """``x`` as it survives a float32 round trip (what the controller sees)."""
    return float(_F32.unpack(_F32.pack(x))[0])


# --- report packets --------------------------------------------------------


class ReportKind(Enum):
    """The three report ports the SDK can use (``report_type`` of ``XArmAPI``)."""

    NORMAL = "normal"  # 30001
    RICH = "rich"  # 30002, the SDK's default
    REAL = "real"  # 30003

    @property
    def length(self) -> int:
        return REPORT_LENGTHS[self]


# Constant lengths we send. Rich: the normal part (145), the rich block up to
# the servo codes (245, the SDK's minimum), then temperatures, real-time speeds,
# the counter and the world offset (312); fields past 312 are optional for the
# SDK (it checks the length before each) and we leave them out.
REPORT_LENGTHS: dict[ReportKind, int] = {
    ReportKind.REAL: 87,
    ReportKind.NORMAL: 145,
    ReportKind.RICH: 312,
}


@dataclass(frozen=True)
class ReportState:
    """What a report packet carries (units as the SDK expects: rad, mm, N·m)."""

    state: int = 4
    mode: int = 0
    cmd_num: int = 0
    angles: tuple[float, ...] = (0.0,) * 7
    pose: tuple[float, ...] = (0.0,) * 6
    torque: tuple[float, ...] = (0.0,) * 7
    mtbrake: int = 0
    mtable: int = 0
    error_code: int = 0
    warn_code: int = 0
    pose_offset: tuple[float, ...] = (0.0,) * 6
    tcp_load: tuple[float, ...] = (0.0,) * 4
    collis_sens: int = 3
    teach_sens: int = 3
    gravity: tuple[float, ...] = (0.0, 0.0, -1.0)
    arm_type: int = 6
    axis: int = 6
    # tcp jerk, min acc, max acc, min speed, max speed (mm/s^3, mm/s^2, mm/s)
    tcp_limits: tuple[float, ...] = (1000.0, 1.0, 50000.0, 0.1, 1000.0)
    # joint jerk, min acc, max acc, min speed, max speed (rad/s^3, rad/s^2, rad/s)
    joint_limits: tuple[float, ...] = (20.0, 0.01, 20.0, 0.0001, 3.141592653589793)
    rot_limits: tuple[float, ...] = (0.0, 0.0)
    servo_codes: tuple[int, ...] = (0,) * 16
    temperatures: tuple[int, ...] = (30,) * 7
    tcp_speed: float = 0.0
    joint_speeds: tuple[float, ...] = (0.0,) * 7
    count: int = 0
    world_offset: tuple[float, ...] = (0.0,) * 6


_SIZES = {
    "angles": 7,
    "pose": 6,
    "torque": 7,
    "pose_offset": 6,
    "tcp_load": 4,
    "gravity": 3,
    "tcp_limits": 5,
    "joint_limits": 5,
    "rot_limits": 2,
    "servo_codes": 16,
    "temperatures": 7,
    "joint_speeds": 7,
    "world_offset": 6,
}


def _check_report(st: ReportState) -> None:
    for name, n in _SIZES.items():
        if len(getattr(st, name)) != n:
            raise ValueError(f"report field {name} needs {n} values")
    if not (0 <= st.state <= 15 and 0 <= st.mode <= 15):
        raise ValueError("state and mode are 4-bit fields")


def encode_report(kind: ReportKind, st: ReportState) -> bytes:
    """One report packet of ``kind.length`` bytes, laid out where the SDK reads
    each field (``xarm/x3/base.py``, ``_handle_report_data``)."""
    _check_report(st)
    head = struct.pack(">IBH", kind.length, (st.mode << 4) | st.state, st.cmd_num & 0xFFFF)
    out = bytearray(head + pack_f32(st.angles) + pack_f32(st.pose) + pack_f32(st.torque))
    if kind is not ReportKind.REAL:
        out += bytes([st.mtbrake, st.mtable, st.error_code, st.warn_code])
        out += pack_f32(st.pose_offset) + pack_f32(st.tcp_load)
        out += bytes([st.collis_sens, st.teach_sens]) + pack_f32(st.gravity)
    if kind is ReportKind.RICH:
        out += bytes([st.arm_type, st.axis, 0, 0, 0, 0])  # type, axis, master/slave/tid/fid
        out += bytes(30)  # 151..181: version text, unused by the SDK
        out += pack_f32(st.tcp_limits) + pack_f32(st.joint_limits) + pack_f32(st.rot_limits)
        out += bytes(st.servo_codes)
        out += struct.pack(">7b", *st.temperatures)
        out += pack_f32((st.tcp_speed, *st.joint_speeds))
        out += struct.pack(">I", st.count & 0xFFFFFFFF)
        out += pack_f32(st.world_offset)
    if len(out) != kind.length:  # pragma: no cover - a layout bug, caught by the tests
        raise AssertionError(f"{kind.value} report is {len(out)} bytes, not {kind.length}")
    return bytes(out)


def decode_report(kind: ReportKind, data: bytes) -> ReportState:
    """The fields of one packet, read at the SDK's offsets (the inverse of
    ``encode_report`` up to float32 rounding)."""
    if len(data) < kind.length:
        raise DecodeError(
            "short", f"{kind.value} report needs {kind.length} bytes, got {len(data)}"
        )
    (size,) = struct.unpack_from(">I", data)
    if size != len(data):
        raise DecodeError("bad_length", f"length field {size}, packet {len(data)} bytes")
    b = data
    values: dict[str, object] = {
        "state": b[4] & 0x0F,
        "mode": b[4] >> 4,
        "cmd_num": struct.unpack_from(">H", b, 5)[0],
        "angles": f32_values(b, 7, 7),
        "pose": f32_values(b, 35, 6),
        "torque": f32_values(b, 59, 7),
    }
    if kind is not ReportKind.REAL:
        values |= {
            "mtbrake": b[87],
            "mtable": b[88],
            "error_code": b[89],
            "warn_code": b[90],
            "pose_offset": f32_values(b, 91, 6),
            "tcp_load": f32_values(b, 115, 4),
            "collis_sens": b[131],
            "teach_sens": b[132],
            "gravity": f32_values(b, 133, 3),
        }
    if kind is ReportKind.RICH:
        speeds = f32_values(b, 252, 8)
        values |= {
            "arm_type": b[145],
            "axis": b[146],
            "tcp_limits": f32_values(b, 181, 5),
            "joint_limits": f32_values(b, 201, 5),
            "rot_limits": f32_values(b, 221, 2),
            "servo_codes": tuple(b[229:245]),
            "temperatures": struct.unpack_from(">7b", b, 245),
            "tcp_speed": speeds[0],
            "joint_speeds": speeds[1:],
            "count": struct.unpack_from(">I", b, 284)[0],
            "world_offset": f32_values(b, 288, 6),
        }
    return ReportState(**values)  # type: ignore[arg-type]


@dataclass
class ReportSplitter:
    """Splits a report stream into packets the way the SDK does: the first
    packet's length field fixes the length of all; a packet whose length field
    differs is an error (the SDK closes the connection), counted here."""

    size: int = 0
    errors: Counter[str] = field(default_factory=Counter)
    _buf: bytearray = field(default_factory=bytearray)

    def feed(self, data: bytes) -> list[bytes]:
        self._buf += data
        out: list[bytes] = []
        while True:
            if self.size == 0:
                if len(self._buf) < 4:
                    break
                (size,) = struct.unpack_from(">I", self._buf)
                if not REPORT_LENGTHS[ReportKind.REAL] <= size <= 4096:
                    self.errors["bad_length"] += 1
                    del self._buf[0]
                    continue
                self.size = size
            if len(self._buf) < self.size:
                break
            pkt = bytes(self._buf[: self.size])
            del self._buf[: self.size]
            if struct.unpack_from(">I", pkt)[0] != self.size:
                self.errors["length_changed"] += 1
                continue
            out.append(pkt)
        return out
