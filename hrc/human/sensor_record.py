"""The body of a sensor capture record (link type 149): one msgpack map per sample.

::

    {"version": 1, "sensor": "room",   # the [[sensors]] id
     "t_ns": u64,                      # human host CLOCK_MONOTONIC when it arrived
     "values": [numbers]}              # float64, as the struct format decoded them

Decoding bounds the unpacker and checks every field, so hostile bytes raise
``DecodeError`` and nothing else (as the mocap records, hrc.mocap.record).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any, Final

import msgpack

from hrc.errors import DecodeError

RECORD_VERSION: Final[int] = 1
MAX_RECORD_SIZE: Final[int] = 512
MAX_VALUES: Final[int] = 16
_ID_RE: Final = re.compile(r"^[a-z0-9_-]{1,32}$")
_U64_MAX: Final = (1 << 64) - 1
_UNPACK_LIMITS: Final[dict[str, int]] = {
    "max_str_len": 32,
    "max_bin_len": 0,
    "max_array_len": MAX_VALUES,
    "max_map_len": 8,
    "max_ext_len": 0,
}


@dataclass(frozen=True, slots=True)
class SensorSample:
    sensor: str
    t_ns: int
    values: tuple[float, ...]

    def __post_init__(self) -> None:
        if not _ID_RE.fullmatch(self.sensor):
            raise ValueError(f"sensor id {self.sensor!r}: 1-32 of a-z 0-9 _ -")
        if not 0 <= self.t_ns <= _U64_MAX:
            raise ValueError(f"t_ns {self.t_ns} is not a u64")
        if not 1 <= len(self.values) <= MAX_VALUES:
            raise ValueError(f"a sample has 1..{MAX_VALUES} values, got {len(self.values)}")
        if not all(isinstance(v, float) and math.isfinite(v) for v in self.values):
            raise ValueError("values must be finite floats")


def encode_sensor_record(sample: SensorSample) -> bytes:
    body = {
        "version": RECORD_VERSION,
        "sensor": sample.sensor,
        "t_ns": sample.t_ns,
        "values": list(sample.values),
    }
    out: bytes = msgpack.packb(body, use_single_float=False)
    return out


def _bad(detail: str) -> DecodeError:
    return DecodeError("bad_sensor_record", detail)


def decode_sensor_record(data: bytes) -> SensorSample:
    """The sample in ``data``; ``DecodeError`` for anything that is not one."""
    if len(data) > MAX_RECORD_SIZE:
        raise _bad(f"{len(data)} bytes, at most {MAX_RECORD_SIZE}")
    try:
        body: Any = msgpack.unpackb(data, raw=False, strict_map_key=True, **_UNPACK_LIMITS)
    except (ValueError, TypeError, msgpack.ExtraData, msgpack.FormatError, msgpack.StackError) as e:
        raise _bad(f"not one msgpack map: {type(e).__name__}") from None
    if not isinstance(body, dict):
        raise _bad("not a map")
    if body.get("version") != RECORD_VERSION or type(body.get("version")) is not int:
        raise _bad(f"version {body.get('version')!r}, expected {RECORD_VERSION}")
    if set(body) != {"version", "sensor", "t_ns", "values"}:
        raise _bad(f"keys {sorted(map(str, body))}")
    sensor, t_ns, values = body["sensor"], body["t_ns"], body["values"]
    if not isinstance(sensor, str):
        raise _bad("sensor is not a string")
    if type(t_ns) is not int:
        raise _bad("t_ns is not an integer")
    if not isinstance(values, list) or not all(type(v) in (int, float) for v in values):
        raise _bad("values is not an array of numbers")
    try:
        return SensorSample(sensor, t_ns, tuple(float(v) for v in values))
    except ValueError as exc:
        raise _bad(str(exc)) from None
