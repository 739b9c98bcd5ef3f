"""Wire protocol v1: sans-IO codecs for FRAME and CONTROL datagrams."""

from __future__ import annotations

from hrc.errors import DecodeError
from hrc.wire.constants import (
    CONTROL_MAX_SIZE,
    DEFAULT_PORT,
    FRAME_SIZE,
    MAGIC,
    VERSION,
    FrameFlags,
    Kind,
    MarkerState,
    TrailerKind,
)
from hrc.wire.control import (
    ControlDatagram,
    ControlMessage,
    Explanation,
    Hello,
    Ping,
    Pong,
    Status,
    StatusRequest,
    Stop,
    Subscribe,
    Unsubscribe,
    decode_control,
    encode_control,
)
from hrc.wire.frame import FrameDatagram, decode_frame, encode_frame
from hrc.wire.trailer import CRC32, Crc32Trailer, MacTrailer, Trailer

Datagram = FrameDatagram | ControlDatagram


def decode_datagram(data: bytes | memoryview, trailer: Trailer = CRC32) -> Datagram:
    """Decode either kind; every defect raises ``DecodeError``."""
    if len(data) < 4:
        raise DecodeError("short", f"{len(data)} bytes")
    if data[3] == Kind.FRAME:
        return decode_frame(data, trailer)
    if data[3] == Kind.CONTROL:
        return decode_control(data, trailer)
    if data[0:2] != MAGIC:
        raise DecodeError("bad_magic", f"magic {bytes(data[0:2])!r}")
    raise DecodeError("bad_kind", f"kind {data[3]}")


__all__ = [
    "CONTROL_MAX_SIZE",
    "CRC32",
    "DEFAULT_PORT",
    "FRAME_SIZE",
    "MAGIC",
    "VERSION",
    "ControlDatagram",
    "ControlMessage",
    "Crc32Trailer",
    "Datagram",
    "DecodeError",
    "Explanation",
    "FrameDatagram",
    "FrameFlags",
    "Hello",
    "Kind",
    "MacTrailer",
    "MarkerState",
    "Ping",
    "Pong",
    "Status",
    "StatusRequest",
    "Stop",
    "Subscribe",
    "Trailer",
    "TrailerKind",
    "Unsubscribe",
    "decode_control",
    "decode_datagram",
    "decode_frame",
    "encode_control",
    "encode_frame",
]
