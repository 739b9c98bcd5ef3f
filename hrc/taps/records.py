"""The taps' messages as JSON, with a JSON Schema per topic (sans-IO).

One form for every tap that writes JSON (MCAP channels, zenoh payloads for
decisions and explanations), so a Foxglove layout built on a live log opens a
converted capture too. Numbers that JSON cannot hold (NaN, inf in servo
statistics before the first tick) become ``null``; every schema allows it.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from typing import Any, Final

from hrc.fingers import FINGERS
from hrc.wire import FrameDatagram, FrameFlags, MarkerState

AXES: Final[tuple[str, str, str]] = ("x", "y", "z")
#: The arm's command: 6 joints (rad) and the gripper (0..850).
JOINTS: Final[tuple[str, ...]] = ("j1", "j2", "j3", "j4", "j5", "j6", "gripper")

_NUM: Final[dict[str, Any]] = {"type": ["number", "null"]}
_INT: Final[dict[str, Any]] = {"type": "integer"}
_STR: Final[dict[str, Any]] = {"type": "string"}
_BOOL: Final[dict[str, Any]] = {"type": "boolean"}


def _obj(props: Mapping[str, Any], *, title: str = "", extra: bool = False) -> dict[str, Any]:
    out: dict[str, Any] = {"type": "object", "properties": dict(props)}
    if title:
        out["title"] = title
    if not extra:
        out["additionalProperties"] = False
    return out


def _per_finger(item: Mapping[str, Any]) -> dict[str, Any]:
    return _obj(dict.fromkeys(FINGERS, item))


def _list(item: Mapping[str, Any]) -> dict[str, Any]:
    return {"type": "array", "items": dict(item)}


def finite(x: float) -> float | None:
    v = float(x)
    return v if math.isfinite(v) else None


def clean(obj: Any) -> Any:
    """``obj`` with non-finite floats as None, tuples as lists, numpy scalars as Python."""
    if isinstance(obj, Mapping):
        return {str(k): clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [clean(v) for v in obj]
    if isinstance(obj, bool) or obj is None or isinstance(obj, str):
        return obj
    if isinstance(obj, int):
        return obj
    if hasattr(obj, "item"):  # a numpy scalar
        return clean(obj.item())
    if isinstance(obj, float):
        return finite(obj)
    return str(obj)


def dumps(obj: Any) -> bytes:
    return json.dumps(clean(obj), separators=(",", ":"), allow_nan=False).encode("utf-8")


# -- the messages ----------------------------------------------------------------


def frame_message(frame: FrameDatagram) -> dict[str, Any]:
    flags = int(frame.flags)
    pos = frame.positions
    return {
        "session_id": frame.session_id,
        "seq": frame.seq,
        "t_send_ns": frame.t_send_ns,
        "t_glove_ns": frame.t_glove_ns,
        "t_mocap_ns": frame.t_mocap_ns,
        "mocap_frame": frame.mocap_frame,
        "glove_counter": frame.glove_counter,
        "glove_missed": frame.glove_missed,
        "flags": flags,
        "flag_names": [f.name for f in FrameFlags if f.value and flags & f.value],
        "pressure": dict(zip(FINGERS, frame.pressures, strict=True)),
        "fingertip": {
            f: {a: finite(pos[3 * i + k]) for k, a in enumerate(AXES)}
            for i, f in enumerate(FINGERS)
        },
        "marker": {
            f: MarkerState(s).name.lower()
            for f, s in zip(FINGERS, frame.marker_states, strict=True)
        },
    }


def probs_message(classes: Sequence[str], probs: Sequence[float]) -> dict[str, float | None]:
    names = list(classes) or [f"class{k}" for k in range(len(probs))]
    return {n: finite(p) for n, p in zip(names, probs, strict=False)}


def intent_message(classes: Sequence[str], probs: Sequence[float]) -> dict[str, Any]:
    p = probs_message(classes, probs)
    scores = {k: -1.0 if v is None else v for k, v in p.items()}
    best = max(scores, key=scores.__getitem__) if scores else ""
    return {"probs": p, "best": best}


def decision_message(
    t_s: float, gesture: str, reason: str, classes: Sequence[str], probs: Sequence[float]
) -> dict[str, Any]:
    return {
        "t_s": finite(t_s),
        "gesture": gesture,
        "reason": reason,
        "probs": probs_message(classes, probs),
    }


def joints_message(q: Sequence[float], row: int | None = None) -> dict[str, Any]:
    out: dict[str, Any] = {n: finite(v) for n, v in zip(JOINTS, q, strict=False)}
    if row is not None:
        out["row"] = row
    return out


def row_stats(rows: Any) -> dict[str, Any]:
    """First, last, min and max of each joint of an (N, 7) trajectory."""
    if len(rows) == 0:
        return {}
    return {
        "first": joints_message(rows[0]),
        "last": joints_message(rows[-1]),
        "min": joints_message(rows.min(axis=0)),
        "max": joints_message(rows.max(axis=0)),
    }


# -- the schemas -------------------------------------------------------------------

_JOINTS_OBJ: Final = _obj(dict.fromkeys(JOINTS, _NUM), extra=True)

SCHEMAS: Final[dict[str, dict[str, Any]]] = {
    "hrc.Frame": _obj(
        {
            "session_id": _INT,
            "seq": _INT,
            "t_send_ns": _INT,
            "t_glove_ns": _INT,
            "t_mocap_ns": _INT,
            "mocap_frame": _INT,
            "glove_counter": _INT,
            "glove_missed": _INT,
            "flags": _INT,
            "flag_names": _list(_STR),
            "pressure": _per_finger(_INT),
            "fingertip": _per_finger(_obj(dict.fromkeys(AXES, _NUM))),
            "marker": _per_finger({"enum": [s.name.lower() for s in MarkerState]}),
        },
        title="FRAME datagram (protocol/SPEC.md section 3); times: human host monotonic ns",
    ),
    "hrc.Intent": _obj(
        {"probs": {"type": "object", "additionalProperties": _NUM}, "best": _STR},
        title="intent model probabilities per class, one per accepted FRAME",
    ),
    "hrc.Decision": _obj(
        {
            "t_s": _NUM,
            "gesture": _STR,
            "reason": _STR,
            "probs": {"type": "object", "additionalProperties": _NUM},
        },
        title="a decision of the intent decoder",
    ),
    "hrc.Explanation": _obj(
        {
            "event": {"enum": ["decision", "action", "done"]},
            "t_s": _NUM,
            "n": _INT,
            "decoder": _STR,
            "gesture": _STR,
            "prob": _NUM,
            "history": _list(_NUM),
            "parse": _list(_STR),
            "next": {"type": "object", "additionalProperties": _NUM},
            "action": _STR,
            "reason": _STR,
            "rejected": _list(_STR),
            "pressure": _list(_NUM),
            "colour": _list(_STR),
        },
        title="explanation record (docs/explanations.md)",
        extra=True,
    ),
    "hrc.Command": _obj(
        {
            "gesture": _STR,
            "rows": _INT,
            "rows_sent": _INT,
            "approach_ticks": _INT,
            "period_ns": _INT,
            "t0_ns": _INT,
            "skipped_ticks": _INT,
            "stopped": _BOOL,
            "arm_error": _INT,
            "duration_ns": _INT,
            "first": _JOINTS_OBJ,
            "last": _JOINTS_OBJ,
            "min": _JOINTS_OBJ,
            "max": _JOINTS_OBJ,
        },
        title="a trajectory the servo process ran, and how it ended",
    ),
    "hrc.JointCommand": _obj(
        {**dict.fromkeys(JOINTS, _NUM), "row": _INT},
        title="one row commanded by the servo loop (rad; gripper 0..850), at its grid time",
    ),
    "hrc.Joints": _obj(
        dict.fromkeys(JOINTS, _NUM), title="arm joints read by hrc-robot record (rad; gripper)"
    ),
    "hrc.ServoStats": _obj(
        {
            "ticks": _INT,
            "deadline_misses": _INT,
            "stalls": _INT,
            "skipped_ticks": _INT,
            "gripper_commands": _INT,
            "lateness_us": {"type": "object", "additionalProperties": _NUM},
            "period_error_us": {"type": "object", "additionalProperties": _NUM},
            "rtt_us": {"type": "object", "additionalProperties": _NUM},
        },
        title="servo loop statistics (docs/servo.md), one per heartbeat",
        extra=True,
    ),
    "hrc.Glove": _obj(
        {"pressure": _per_finger(_INT), "missed": _INT, "resync": _BOOL},
        title="a verified glove frame (from the capture's glove reads)",
    ),
    "hrc.Mocap": _obj(
        {
            "t_ns": _INT,
            "frame": _INT,
            "fingertip": _per_finger(_obj(dict.fromkeys(AXES, _NUM))),
            "marker": _per_finger({"enum": [s.name.lower() for s in MarkerState]}),
        },
        title="a mocap sample (from the capture's mocap records)",
    ),
    "hrc.Control": _obj(
        {"src": _STR, "dst": _STR, "session_id": _INT, "seq": _INT, "type": _STR},
        title="a CONTROL datagram (protocol/SPEC.md section 5)",
        extra=True,
    ),
}

#: topic -> schema name. The MCAP channels and the zenoh key suffixes.
TOPICS: Final[dict[str, str]] = {
    "/hrc/frame": "hrc.Frame",
    "/hrc/intent": "hrc.Intent",
    "/hrc/decision": "hrc.Decision",
    "/hrc/explanation": "hrc.Explanation",
    "/hrc/command": "hrc.Command",
    "/hrc/joint_command": "hrc.JointCommand",
    "/hrc/joints": "hrc.Joints",
    "/hrc/servo_stats": "hrc.ServoStats",
    "/hrc/glove": "hrc.Glove",
    "/hrc/mocap": "hrc.Mocap",
    "/hrc/control": "hrc.Control",
}


def schema_bytes(name: str) -> bytes:
    schema = {"$schema": "https://json-schema.org/draft/2020-12/schema", **SCHEMAS[name]}
    return json.dumps(schema, separators=(",", ":")).encode("utf-8")
