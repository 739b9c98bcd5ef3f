"""The JSON form of decoded datagrams (golden vectors, ``hrc-robot decode-udp``).

Field names and units follow protocol/SPEC.md; floats are the float32 values on
the wire, converted exactly to Python floats.
"""

from __future__ import annotations

import dataclasses
import math
import struct
from typing import Any, Final

from hrc.fingers import FINGERS
from hrc.wire.constants import (
    CONTROL_HEADER_SIZE,
    TRAILER_SIZE,
    VERSION,
    FrameFlags,
    MarkerState,
    TrailerKind,
)
from hrc.wire.control import ControlDatagram
from hrc.wire.frame import BODY_SIZE, FrameDatagram

AXES: Final[tuple[str, ...]] = ("x", "y", "z")


def f32(x: float) -> float:
    """``x`` rounded to the nearest float32, as a Python float."""
    value: float = struct.unpack("<f", struct.pack("<f", x))[0]
    return value


def _json_float(x: float) -> float:
    if not math.isfinite(x):  # pragma: no cover - generator bug, never on purpose
        raise ValueError("golden vectors carry finite floats only")
    return x


# ------------------------------------------------------------------ expected JSON forms


def frame_json(
    frame: FrameDatagram,
    data: bytes,
    description: str,
    trailer_kind: TrailerKind = TrailerKind.CRC32,
) -> dict[str, Any]:
    """The decoded form of a valid FRAME, from the values that were encoded."""
    flags = int(frame.flags)
    positions = [f32(p) for p in frame.positions]
    marker_word = 0
    for k, s in enumerate(frame.marker_states):
        marker_word |= int(s) << (2 * k)
    return {
        "valid": True,
        "kind": "frame",
        "description": description,
        "size": len(data),
        "canonical": True,
        "version": VERSION,
        "flags": flags,
        "flag_names": [f.name for f in FrameFlags if f.value and flags & f.value],
        "trailer_kind": int(trailer_kind),
        "marker_word": marker_word,
        "marker_states": {
            finger: MarkerState(s).name.lower()
            for finger, s in zip(FINGERS, frame.marker_states, strict=True)
        },
        "session_id": frame.session_id,
        "seq": frame.seq,
        "t_send_ns": frame.t_send_ns,
        "t_glove_ns": frame.t_glove_ns,
        "t_mocap_ns": frame.t_mocap_ns,
        "mocap_frame": frame.mocap_frame,
        "glove_counter": frame.glove_counter,
        "pressures": dict(zip(FINGERS, frame.pressures, strict=True)),
        "glove_missed": min(frame.glove_missed, 255),
        "positions": {
            finger: {axis: _json_float(positions[3 * i + a]) for a, axis in enumerate(AXES)}
            for i, finger in enumerate(FINGERS)
        },
        "trailer": data[BODY_SIZE:].hex(),
    }


def _field_json(value: Any) -> Any:
    if isinstance(value, tuple):
        return [_field_json(v) for v in value]
    if isinstance(value, dict):
        return {k: _field_json(v) for k, v in value.items()}
    if isinstance(value, float):
        return _json_float(value)
    return value


def control_json(
    dgram: ControlDatagram,
    data: bytes,
    description: str,
    *,
    canonical: bool,
    trailer_kind: TrailerKind = TrailerKind.CRC32,
) -> dict[str, Any]:
    """The decoded form of a valid CONTROL: header values and every message field."""
    msg = dgram.message
    body_len = len(data) - CONTROL_HEADER_SIZE - TRAILER_SIZE
    return {
        "valid": True,
        "kind": "control",
        "description": description,
        "size": len(data),
        "canonical": canonical,
        "version": VERSION,
        "flags": 0,
        "trailer_kind": int(trailer_kind),
        "body_len": body_len,
        "session_id": dgram.session_id,
        "seq": dgram.seq,
        "type": msg.TYPE,
        "fields": {f.name: _field_json(getattr(msg, f.name)) for f in dataclasses.fields(msg)},
        "body": data[CONTROL_HEADER_SIZE : CONTROL_HEADER_SIZE + body_len].hex(),
        "trailer": data[-TRAILER_SIZE:].hex(),
    }
