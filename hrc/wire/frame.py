"""FRAME datagrams: one glove frame with the newest mocap sample (SPEC.md section 3).

Fixed layout, 124 bytes, little-endian, one precompiled ``struct.Struct``.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field
from typing import Final

import numpy as np
import numpy.typing as npt

from hrc.errors import DecodeError
from hrc.fingers import N_FINGERS
from hrc.wire.constants import (
    FRAME_FLAGS_MASK,
    FRAME_SIZE,
    MAGIC,
    TRAILER_SIZE,
    VERSION,
    FrameFlags,
    Kind,
    MarkerState,
)
from hrc.wire.trailer import CRC32, Trailer

# magic, version, kind, flags, trailer kind, marker states, session, sequence,
# t_send, t_glove, t_mocap, mocap frame, glove counter, pressures, glove missed,
# 2 reserved bytes, 15 float32 positions.
_BODY: Final = struct.Struct("<2sBBBBHIIQQQII5sB2x15f")
BODY_SIZE: Final[int] = _BODY.size
assert BODY_SIZE + TRAILER_SIZE == FRAME_SIZE

_U32_MAX: Final = 0xFFFFFFFF
_U64_MAX: Final = 0xFFFFFFFFFFFFFFFF
_MARKER_MAX: Final = max(MarkerState)
#: Offset of the two reserved bytes (after glove_missed); they must be zero.
_RESERVED: Final = slice(54, 56)


def _pack_markers(states: tuple[MarkerState, ...]) -> int:
    word = 0
    for k, s in enumerate(states):
        word |= int(s) << (2 * k)
    return word


_MARKER_TABLE: Final[dict[int, tuple[MarkerState, ...]]] = {}


def _unpack_markers(word: int) -> tuple[MarkerState, ...]:
    # 10 meaningful bits: a lookup table of the 3**5 valid words keeps decode loop-free.
    try:
        return _MARKER_TABLE[word]
    except KeyError:
        raise DecodeError("bad_markers", f"marker-state word 0x{word:04x}") from None


def _fill_marker_table() -> None:
    states = list(MarkerState)
    for code in range(len(states) ** N_FINGERS):
        combo = []
        c = code
        for _ in range(N_FINGERS):
            combo.append(states[c % len(states)])
            c //= len(states)
        t = tuple(combo)
        _MARKER_TABLE[_pack_markers(t)] = t


_fill_marker_table()

_ALL_SEEN: Final = (MarkerState.SEEN,) * N_FINGERS
_ZERO_POS: Final = (0.0,) * (3 * N_FINGERS)


@dataclass(frozen=True, slots=True)
class FrameDatagram:
    """A decoded FRAME. Times are the human host's monotonic clock, ns."""

    session_id: int
    seq: int
    t_send_ns: int
    t_glove_ns: int
    t_mocap_ns: int
    mocap_frame: int
    glove_counter: int
    pressures: tuple[int, ...]
    positions: tuple[float, ...] = _ZERO_POS
    marker_states: tuple[MarkerState, ...] = _ALL_SEEN
    flags: FrameFlags = FrameFlags.NONE
    glove_missed: int = 0
    trailer: bytes = field(default=b"", compare=False, repr=False)

    def positions_mm(self) -> npt.NDArray[np.float32]:
        """Fingertip positions as a (5, 3) array, table frame, mm."""
        return np.asarray(self.positions, dtype=np.float32).reshape(N_FINGERS, 3)


def encode_frame(frame: FrameDatagram, trailer: Trailer = CRC32) -> bytes:
    """Serialise ``frame``; raises ``ValueError`` for values that do not fit."""
    if len(frame.pressures) != N_FINGERS or len(frame.marker_states) != N_FINGERS:
        raise ValueError("pressures and marker_states need one entry per finger")
    if len(frame.positions) != 3 * N_FINGERS:
        raise ValueError("positions needs 15 values (5 fingertips x xyz)")
    if not all(map(math.isfinite, frame.positions)):
        raise ValueError("positions must be finite")
    if int(frame.flags) & ~FRAME_FLAGS_MASK:
        raise ValueError(f"unknown flag bits 0x{int(frame.flags):02x}")
    if frame.session_id == 0:
        raise ValueError("session id 0 is reserved")
    try:
        body = _BODY.pack(
            MAGIC,
            VERSION,
            Kind.FRAME,
            int(frame.flags),
            trailer.kind,
            _pack_markers(frame.marker_states),
            frame.session_id,
            frame.seq,
            frame.t_send_ns,
            frame.t_glove_ns,
            frame.t_mocap_ns,
            frame.mocap_frame,
            frame.glove_counter,
            bytes(frame.pressures),
            min(frame.glove_missed, 255),
            *frame.positions,
        )
    except (struct.error, ValueError, OverflowError) as exc:
        raise ValueError(f"frame field out of range: {exc}") from exc
    return body + trailer.seal(body)


def check_header(data: bytes | memoryview, kind: Kind, trailer: Trailer) -> None:
    """Validate the 6 common header bytes; raise ``DecodeError``."""
    if data[0:2] != MAGIC:
        raise DecodeError("bad_magic", f"magic {bytes(data[0:2])!r}")
    if data[2] != VERSION:
        raise DecodeError("bad_version", f"version {data[2]}, this build speaks {VERSION}")
    if data[3] != kind:
        raise DecodeError("bad_kind", f"kind {data[3]}")
    if data[5] != trailer.kind:
        raise DecodeError("bad_trailer_kind", f"trailer kind {data[5]}, expected {trailer.kind}")


def decode_frame(data: bytes | memoryview, trailer: Trailer = CRC32) -> FrameDatagram:
    """Parse and validate a FRAME datagram; any defect raises ``DecodeError``."""
    n = len(data)
    if n < FRAME_SIZE:
        raise DecodeError("short", f"{n} bytes, a FRAME is {FRAME_SIZE}")
    if n > FRAME_SIZE:
        raise DecodeError("long", f"{n} bytes, a FRAME is {FRAME_SIZE}")
    check_header(data, Kind.FRAME, trailer)
    view = memoryview(data)
    if not trailer.verify(view[:BODY_SIZE], view[BODY_SIZE:]):
        raise DecodeError("bad_trailer", "integrity check failed")
    (
        _magic,
        _version,
        _kind,
        flags,
        _tk,
        markers,
        session_id,
        seq,
        t_send,
        t_glove,
        t_mocap,
        mocap_frame,
        glove_counter,
        pressures,
        glove_missed,
        *positions,
    ) = _BODY.unpack_from(view)
    if flags & ~FRAME_FLAGS_MASK:
        raise DecodeError("bad_flags", f"reserved flag bits set: 0x{flags:02x}")
    if view[_RESERVED.start] or view[_RESERVED.start + 1]:
        raise DecodeError("bad_reserved", f"reserved bytes {bytes(view[_RESERVED]).hex()}")
    if not all(map(math.isfinite, positions)):
        raise DecodeError("bad_position", "non-finite fingertip coordinate")
    if session_id == 0:
        raise DecodeError("bad_session", "session id 0 is reserved")
    return FrameDatagram(
        session_id=session_id,
        seq=seq,
        t_send_ns=t_send,
        t_glove_ns=t_glove,
        t_mocap_ns=t_mocap,
        mocap_frame=mocap_frame,
        glove_counter=glove_counter,
        pressures=tuple(pressures),
        positions=tuple(positions),
        marker_states=_unpack_markers(markers),
        flags=FrameFlags(flags),
        glove_missed=glove_missed,
        trailer=bytes(view[BODY_SIZE:]),
    )


__all__ = ["BODY_SIZE", "FrameDatagram", "check_header", "decode_frame", "encode_frame"]
