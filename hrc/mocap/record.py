"""The body of a mocap capture record (link type 148): one msgpack map per frame.

protocol/SPEC.md section 10 defines it; in short::

    {"version": 1, "frame": u32, "t_ns": u64,
     "positions": [15 numbers],        # table frame, mm, thumb xyz .. pinky xyz
     "states": [5 ints],               # MarkerState: 0 SEEN, 1 EXTRAPOLATED, 2 LOST
     "visible": [5 bools],             # optional, with "raw": what the cameras saw
     "raw": [15 numbers],              # optional: world frame, mm, 0.0 where not visible
     "table": [12 numbers]}            # optional: table1..table4 xyz, world frame, mm

``raw``/``visible`` keep the observation the sample was made from, so a capture
can be filled again with another filler or table calibration. Decoding bounds
the unpacker and checks every field, so hostile bytes raise ``DecodeError``
and nothing else.
"""

from __future__ import annotations

import math
from typing import Any, Final

import msgpack
import numpy as np

from hrc.errors import DecodeError
from hrc.fingers import N_FINGERS
from hrc.mocap.sample import N_TABLE_MARKERS, MarkerObservation, MocapSample
from hrc.wire.constants import MarkerState
from hrc.wire.nesting import nesting_depth

RECORD_VERSION: Final[int] = 1
#: Largest body a decoder accepts; a full record (raw and table) is under 500 bytes.
MAX_RECORD_SIZE: Final[int] = 1024
_UNPACK_LIMITS: Final[dict[str, int]] = {
    "max_str_len": 64,
    "max_bin_len": 64,
    "max_array_len": 16,
    "max_map_len": 16,
    "max_ext_len": 0,
}
#: Nesting limit as for CONTROL bodies (the map is depth 1, its arrays 2).
MAX_DEPTH: Final[int] = 4
_U32_MAX: Final = 0xFFFFFFFF
_U64_MAX: Final = 0xFFFFFFFFFFFFFFFF
_STATES: Final = {int(s): s for s in MarkerState}


def encode_mocap_record(sample: MocapSample, raw: MarkerObservation | None = None) -> bytes:
    """The record body of ``sample``; with ``raw``, also the observation it was made from.

    Floats are written as float64, so ``decode_mocap_record`` returns an equal sample.
    """
    body: dict[str, Any] = {
        "version": RECORD_VERSION,
        "frame": sample.frame,
        "t_ns": sample.t_ns,
        "positions": list(sample.positions),
        "states": [int(s) for s in sample.states],
    }
    if raw is not None:
        seen = np.asarray(raw.visible, dtype=bool)
        # Unseen markers carry no information; zeros keep the body finite.
        world = np.where(seen[:, None], raw.world, 0.0)
        body["visible"] = list(raw.visible)
        body["raw"] = [float(v) for v in world.ravel()]
        if raw.table_markers is not None:
            body["table"] = [float(v) for v in raw.table_markers.ravel()]
    packed: bytes = msgpack.packb(body, use_bin_type=True)
    return packed


def _unpack(data: bytes | bytearray | memoryview) -> dict[Any, Any]:
    if len(data) > MAX_RECORD_SIZE:
        raise DecodeError("oversized", f"mocap record is {len(data)} bytes > {MAX_RECORD_SIZE}")
    try:
        body = msgpack.unpackb(bytes(data), raw=False, **_UNPACK_LIMITS)
    except Exception as exc:  # noqa: BLE001 - msgpack raises many types; all mean "bad body"
        raise DecodeError("bad_msgpack", f"{type(exc).__name__}: {exc}") from None
    if not isinstance(body, dict):
        raise DecodeError("bad_msgpack", "mocap record body must be a map")
    if nesting_depth(body, MAX_DEPTH) > MAX_DEPTH:
        raise DecodeError("too_deep", f"mocap record nests deeper than {MAX_DEPTH}")
    version = body.get("version")
    if version is None:
        raise DecodeError("missing_field", "mocap record needs 'version'")
    if not _is_int(version) or version != RECORD_VERSION:
        raise DecodeError("bad_version", f"mocap record version {version!r}, expected 1")
    return body


def _is_int(v: object) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _field(body: dict[Any, Any], key: str) -> Any:
    if key not in body:
        raise DecodeError("missing_field", f"mocap record needs {key!r}")
    return body[key]


def _uint(body: dict[Any, Any], key: str, top: int) -> int:
    v = _field(body, key)
    if not _is_int(v) or not 0 <= v <= top:
        raise DecodeError("bad_field", f"{key} must be an integer in 0..{top}, got {v!r}")
    result: int = v
    return result


def _numbers(body: dict[Any, Any], key: str, n: int) -> tuple[float, ...]:
    v = _field(body, key)
    if not isinstance(v, list) or len(v) != n:
        raise DecodeError("bad_field", f"{key} must be an array of {n} numbers")
    out = []
    for x in v:
        if not (isinstance(x, float) or _is_int(x)):
            raise DecodeError("bad_field", f"{key} holds {type(x).__name__}, not a number")
        f = float(x)  # a msgpack integer this large is not a position in mm either
        if not math.isfinite(f):
            raise DecodeError("bad_field", f"{key} must be finite, got {x!r}")
        out.append(f)
    return tuple(out)


def _bools(body: dict[Any, Any], key: str, n: int) -> tuple[bool, ...]:
    v = _field(body, key)
    if not isinstance(v, list) or len(v) != n or not all(isinstance(b, bool) for b in v):
        raise DecodeError("bad_field", f"{key} must be an array of {n} bools")
    return tuple(v)


def _sample(body: dict[Any, Any]) -> MocapSample:
    frame = _uint(body, "frame", _U32_MAX)
    t_ns = _uint(body, "t_ns", _U64_MAX)
    positions = _numbers(body, "positions", 3 * N_FINGERS)
    raw_states = _field(body, "states")
    if not isinstance(raw_states, list) or len(raw_states) != N_FINGERS:
        raise DecodeError("bad_field", f"states must be an array of {N_FINGERS} integers")
    states = []
    for s in raw_states:
        if not _is_int(s) or s not in _STATES:
            raise DecodeError("bad_field", f"marker state {s!r} is not 0, 1 or 2")
        states.append(_STATES[s])
    return MocapSample(t_ns, frame, positions, tuple(states))


def decode_mocap_record(data: bytes | bytearray | memoryview) -> MocapSample:
    """The sample in a record body; any defect raises ``DecodeError``.

    Unknown keys are ignored (a later revision may add optional fields).
    """
    return _sample(_unpack(data))


def decode_mocap_observation(data: bytes | bytearray | memoryview) -> MarkerObservation | None:
    """The raw observation a record carries, or ``None`` when it has none.

    ``raw`` and ``visible`` come together (``missing_field`` otherwise);
    ``table`` is optional.
    """
    body = _unpack(data)
    sample = _sample(body)  # a record with a broken sample is broken, raw or not
    if "raw" not in body and "visible" not in body:
        return None
    world = np.asarray(_numbers(body, "raw", 3 * N_FINGERS)).reshape(N_FINGERS, 3)
    visible = _bools(body, "visible", N_FINGERS)
    table = None
    if "table" in body:
        table = np.asarray(_numbers(body, "table", 3 * N_TABLE_MARKERS))
        table = table.reshape(N_TABLE_MARKERS, 3)
    return MarkerObservation(sample.t_ns, sample.frame, world, visible, table)
