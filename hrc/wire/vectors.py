"""Golden test vectors for wire protocol v1 (protocol/SPEC.md).

A deterministic list of named FRAME and CONTROL datagrams -- valid ones that
cover the edge cases of every field, and invalid ones with exactly one defect
each and the ``DecodeError`` reason a conforming decoder reports for it.

    python -m hrc.wire.vectors --write protocol/vectors   # regenerate the files
    python -m hrc.wire.vectors --check protocol/vectors   # verify them (exit 1 on drift)

Each vector becomes ``NAME.bin`` (the datagram) and ``NAME.json`` (its decoded
form, or ``{"valid": false, "reason": ...}``); ``README.md`` describes the
format for other implementations. The expected JSON of a valid vector is built
from the values the generator *meant* to encode, not from the decoder's output,
so a decoder test against these files is not circular.
"""

from __future__ import annotations

import argparse
import json
import math
import struct
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import msgpack

from hrc.fingers import N_FINGERS
from hrc.wire.constants import (
    CONTROL_HEADER_SIZE,
    CONTROL_MAX_BODY,
    FRAME_SIZE,
    MAGIC,
    TRAILER_SIZE,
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
    encode_control,
)
from hrc.wire.frame import BODY_SIZE, FrameDatagram, encode_frame
from hrc.wire.jsonform import control_json, frame_json
from hrc.wire.trailer import CRC32, MacTrailer

#: Where the vectors live in a checkout (``<repo>/protocol/vectors``).
DEFAULT_DIR: Final[Path] = Path(__file__).resolve().parents[2] / "protocol" / "vectors"

U32_MAX: Final[int] = 0xFFFFFFFF
U64_MAX: Final[int] = 0xFFFFFFFFFFFFFFFF
F32_MAX: Final[float] = struct.unpack("<f", b"\xff\xff\x7f\x7f")[0]
F32_MIN_NORMAL: Final[float] = struct.unpack("<f", b"\x00\x00\x80\x00")[0]
F32_MIN_SUBNORMAL: Final[float] = struct.unpack("<f", b"\x01\x00\x00\x00")[0]

# Byte offsets used to build invalid vectors (see SPEC.md section 3).
_OFF_VERSION: Final = 2
_OFF_KIND: Final = 3
_OFF_FLAGS: Final = 4
_OFF_TRAILER_KIND: Final = 5
_OFF_MARKERS: Final = 6
_OFF_SESSION: Final = 8
_OFF_RESERVED: Final = 54
_OFF_POSITIONS: Final = 56
_OFF_BODY_LEN: Final = 6

_CONTROL_HEADER: Final = struct.Struct("<2sBBBBHII")

#: The published, TEST-ONLY MAC key of SPEC.md 4.2 (id 1, bytes 00..1f): never deploy it.
TEST_MAC_KEY_ID: Final[int] = 1
TEST_MAC_KEY: Final[bytes] = bytes(range(32))
TEST_MAC: Final = MacTrailer({TEST_MAC_KEY_ID: TEST_MAC_KEY}, TEST_MAC_KEY_ID)


@dataclass(frozen=True, slots=True)
class Vector:
    """One golden datagram and what decoding it must give."""

    name: str
    description: str
    data: bytes
    #: The decoded form (valid vectors) or ``{"valid": false, "reason": ...}``.
    expected: dict[str, Any]

    @property
    def valid(self) -> bool:
        return bool(self.expected["valid"])

    @property
    def reason(self) -> str | None:
        r = self.expected.get("reason")
        return None if r is None else str(r)


# --------------------------------------------------------------------------- helpers


def reseal(body: bytes | bytearray) -> bytes:
    """``body`` followed by a correct CRC-32 trailer."""
    b = bytes(body)
    return b + CRC32.seal(b)


def _frame_body(data: bytes) -> bytearray:
    return bytearray(data[:BODY_SIZE])


def control_raw(
    body: bytes,
    *,
    session_id: int = 1,
    seq: int = 1,
    flags: int = 0,
    version: int = VERSION,
    trailer_kind: int = TrailerKind.CRC32,
    body_len: int | None = None,
) -> bytes:
    """A CONTROL datagram around arbitrary ``body`` bytes, correctly sealed."""
    head = _CONTROL_HEADER.pack(
        MAGIC,
        version,
        Kind.CONTROL,
        flags,
        trailer_kind,
        len(body) if body_len is None else body_len,
        session_id,
        seq,
    )
    return reseal(head + body)


def _pack(obj: Any) -> bytes:
    packed: bytes = msgpack.packb(obj, use_bin_type=True)
    return packed


def invalid_json(reason: str, description: str) -> dict[str, Any]:
    return {"valid": False, "reason": reason, "description": description}


# --------------------------------------------------------------------------- builders


def _frame(**overrides: Any) -> FrameDatagram:
    base: dict[str, Any] = {
        "session_id": 0x1234ABCD,
        "seq": 42,
        "t_send_ns": 1_000_000_123_456,
        "t_glove_ns": 1_000_000_000_000,
        "t_mocap_ns": 999_995_000_000,
        "mocap_frame": 120_000,
        "glove_counter": 8_700,
        "pressures": (10, 20, 30, 40, 50),
        "positions": (
            12.5,
            -3.25,
            100.0,
            30.0,
            15.5,
            98.75,
            50.0,
            20.0,
            97.5,
            70.0,
            18.0,
            96.25,
            88.0,
            10.0,
            95.0,
        ),
    }
    base.update(overrides)
    return FrameDatagram(**base)


def _valid_frames() -> list[tuple[str, str, FrameDatagram]]:
    seen, extrap, lost = MarkerState.SEEN, MarkerState.EXTRAPOLATED, MarkerState.LOST
    return [
        (
            "frame_minimal",
            (
                "Smallest legal values: session 1, every counter, time and pressure 0, "
                "positions 0, all markers seen, no flags."
            ),
            FrameDatagram(
                session_id=1,
                seq=0,
                t_send_ns=0,
                t_glove_ns=0,
                t_mocap_ns=0,
                mocap_frame=0,
                glove_counter=0,
                pressures=(0,) * N_FINGERS,
            ),
        ),
        (
            "frame_typical",
            (
                "A realistic frame: all markers seen, moderate pressures, fingertips "
                "above the table."
            ),
            _frame(),
        ),
        (
            "frame_inexact_floats",
            (
                "Positions that float32 cannot hold exactly (0.1, 1/3, ...): the "
                "expected values are the float32 roundings."
            ),
            _frame(
                positions=(
                    0.1,
                    0.2,
                    0.3,
                    1 / 3,
                    2 / 3,
                    -1 / 3,
                    123.456,
                    -654.321,
                    1e-3,
                    3.14159265358979,
                    2.718281828459045,
                    1.4142135623730951,
                    -0.7,
                    99.99,
                    1234.5678,
                ),
            ),
        ),
        (
            "frame_markers_all_extrapolated",
            "Every marker extrapolated (state 1): marker word 0x0155.",
            _frame(marker_states=(extrap,) * N_FINGERS),
        ),
        (
            "frame_markers_all_lost",
            "Every marker lost (state 2): marker word 0x02aa.",
            _frame(marker_states=(lost,) * N_FINGERS),
        ),
        (
            "frame_markers_mixed_a",
            "Marker states thumb..pinky = seen, extrapolated, lost, seen, extrapolated.",
            _frame(marker_states=(seen, extrap, lost, seen, extrap)),
        ),
        (
            "frame_markers_mixed_b",
            "Marker states thumb..pinky = lost, seen, extrapolated, lost, seen.",
            _frame(marker_states=(lost, seen, extrap, lost, seen)),
        ),
        (
            "frame_markers_mixed_c",
            "Marker states thumb..pinky = extrapolated, lost, seen, extrapolated, lost.",
            _frame(marker_states=(extrap, lost, seen, extrap, lost)),
        ),
        (
            "frame_flag_mocap_none",
            (
                "MOCAP_NONE (0x01): no mocap sample yet, so positions are zero, markers "
                "lost, mocap time and frame 0."
            ),
            _frame(
                flags=FrameFlags.MOCAP_NONE,
                positions=(0.0,) * 15,
                marker_states=(lost,) * N_FINGERS,
                t_mocap_ns=0,
                mocap_frame=0,
            ),
        ),
        (
            "frame_flag_mocap_stale",
            "MOCAP_STALE (0x02): the newest mocap sample is old; markers extrapolated.",
            _frame(flags=FrameFlags.MOCAP_STALE, marker_states=(extrap,) * N_FINGERS),
        ),
        (
            "frame_flag_glove_resync",
            "GLOVE_RESYNC (0x04) with glove_missed 3: the framer regained phase.",
            _frame(flags=FrameFlags.GLOVE_RESYNC, glove_missed=3),
        ),
        (
            "frame_flags_all",
            "Every defined flag set (0x07).",
            _frame(
                flags=FrameFlags.MOCAP_NONE | FrameFlags.MOCAP_STALE | FrameFlags.GLOVE_RESYNC,
                positions=(0.0,) * 15,
                marker_states=(lost,) * N_FINGERS,
                glove_missed=1,
            ),
        ),
        (
            "frame_pressures_max",
            "Every pressure 255 (255 is payload, not a header, inside a FRAME).",
            _frame(pressures=(255,) * N_FINGERS),
        ),
        (
            "frame_pressures_mixed",
            "Pressures 0, 255, 1, 254, 128.",
            _frame(pressures=(0, 255, 1, 254, 128)),
        ),
        (
            "frame_max_integers",
            (
                "Every integer field at its maximum: session, seq, mocap frame and glove "
                "counter 2^32-1, the three times 2^64-1, glove_missed 255."
            ),
            _frame(
                session_id=U32_MAX,
                seq=U32_MAX,
                t_send_ns=U64_MAX,
                t_glove_ns=U64_MAX,
                t_mocap_ns=U64_MAX,
                mocap_frame=U32_MAX,
                glove_counter=U32_MAX,
                glove_missed=255,
                pressures=(255,) * N_FINGERS,
            ),
        ),
        (
            "frame_extreme_floats",
            (
                "Finite float32 extremes: +-max, smallest normal, smallest subnormal, "
                "negative zero, large negative and tiny values."
            ),
            _frame(
                positions=(
                    F32_MAX,
                    -F32_MAX,
                    F32_MIN_NORMAL,
                    F32_MIN_SUBNORMAL,
                    -F32_MIN_SUBNORMAL,
                    -0.0,
                    -12345.678,
                    -1e30,
                    1e30,
                    -1e-30,
                    65504.0,
                    -65504.0,
                    16777216.0,
                    -16777217.0,
                    1e-38,
                ),
            ),
        ),
        (
            "frame_negative_positions",
            "Every coordinate negative (below / behind the table origin).",
            _frame(positions=tuple(-(i + 1) * 10.5 for i in range(15))),
        ),
    ]


def _ctrl(msg: ControlMessage, session_id: int = 0x1234ABCD, seq: int = 7) -> ControlDatagram:
    return ControlDatagram(session_id=session_id, seq=seq, message=msg)


_HELLO_FULL: Final = Hello(
    software="hrc 0.1.0",
    markers=("thumb", "index", "middle", "ring", "pinky"),
    units="mm",
    frame="table",
    glove_profile="thesis-nano-hc05",
    glove_rate_hz=86.95652173913044,
    mocap_source="optitrack",
    mocap_rate_hz=120.0,
    lease_ms=2000,
)


def _valid_controls() -> list[tuple[str, str, ControlDatagram]]:
    """Canonical CONTROLs: exactly what ``encode_control`` writes."""
    return [
        (
            "control_subscribe",
            "Robot -> human: push FRAMEs for 2 s (renew by resending).",
            _ctrl(Subscribe(lease_ms=2000, name="robot-1")),
        ),
        (
            "control_subscribe_unicode",
            "Subscriber name with non-ASCII text (accents, CJK, an emoji).",
            _ctrl(Subscribe(lease_ms=1500, name="Roboter-Ä ロボット 🤖")),
        ),
        (
            "control_subscribe_max",
            "lease_ms 2^64-1, session and seq 2^32-1.",
            _ctrl(Subscribe(lease_ms=U64_MAX, name=""), session_id=U32_MAX, seq=U32_MAX),
        ),
        (
            "control_subscribe_name_256",
            "A name of exactly 256 UTF-8 bytes (the str limit) made of 2-byte characters.",
            _ctrl(Subscribe(lease_ms=1000, name="é" * 128)),
        ),
        (
            "control_unsubscribe",
            "Robot -> human: stop pushing FRAMEs to me now.",
            _ctrl(Unsubscribe()),
        ),
        (
            "control_hello",
            "Human -> robot answer to subscribe, every field set.",
            _ctrl(_HELLO_FULL),
        ),
        (
            "control_hello_unicode",
            "Hello with non-ASCII software, marker and source names.",
            _ctrl(
                Hello(
                    software="hrc 0.1.0 — Prüfstand",
                    markers=("Daumen", "Zeigefinger", "中指", "Ringfinger", "小指"),
                    mocap_source="Vicon Ω",
                    mocap_rate_hz=100.0,
                    lease_ms=500,
                )
            ),
        ),
        (
            "control_hello_64_markers",
            "Hello whose markers array has 64 entries (the array limit).",
            _ctrl(Hello(software="hrc", markers=tuple(f"m{i:02d}" for i in range(64)))),
        ),
        (
            "control_ping",
            "Clock probe: t1 is the sender's monotonic clock at sending.",
            _ctrl(Ping(id=17, t1_ns=1_000_000_123_456)),
        ),
        (
            "control_ping_max",
            "Ping with id and t1_ns 2^64-1.",
            _ctrl(Ping(id=U64_MAX, t1_ns=U64_MAX)),
        ),
        (
            "control_ping_zero",
            "Ping with id 0 and t1_ns 0.",
            _ctrl(Ping(id=0, t1_ns=0), seq=0),
        ),
        (
            "control_pong",
            "Reply to control_ping: t2 receipt and t3 reply on the answering host's clock.",
            _ctrl(
                Pong(
                    id=17, t1_ns=1_000_000_123_456, t2_ns=5_000_000_200_000, t3_ns=5_000_000_210_000
                ),
                seq=8,
            ),
        ),
        (
            "control_pong_max",
            "Pong with every integer 2^64-1.",
            _ctrl(Pong(id=U64_MAX, t1_ns=U64_MAX, t2_ns=U64_MAX, t3_ns=U64_MAX)),
        ),
        (
            "control_status_request",
            "Ask the peer for its counters.",
            _ctrl(StatusRequest()),
        ),
        (
            "control_status",
            "Counters of every scalar type: unsigned, negative, float, str, bool.",
            _ctrl(
                Status(
                    uptime_s=3600.25,
                    counters={
                        "frames_sent": 313_200,
                        "decode_errors": 0,
                        "clock_offset_ns": -1_250_000,
                        "glove_rate_hz": 86.96,
                        "mocap": "optitrack",
                        "subscribed": True,
                        "degraded": False,
                        "big": U64_MAX,
                        "most_negative": -(1 << 63),
                    },
                )
            ),
        ),
        (
            "control_status_empty",
            "Status with zero uptime and no counters.",
            _ctrl(Status(uptime_s=0.0)),
        ),
        (
            "control_status_unicode_keys",
            "Counter names and values with non-ASCII text.",
            _ctrl(Status(uptime_s=1.5, counters={"Größe": 3, "状態": "良い"})),
        ),
        *(
            (
                f"control_status_part_{p.part}_of_3",
                (
                    f"Part {p.part} of 3 of status answer 42 (6 counters in all):"
                    f" {_PART_NOTES[p.part]}; the three reassemble to one status (SPEC.md 5.3)."
                ),
                _ctrl(p, seq=20 + p.part),
            )
            for p in STATUS_PARTS
        ),
        (
            "control_status_request_part",
            "Ask for part 2 of the status answer 42 (the client's request for a missing part).",
            _ctrl(StatusRequest(answer=42, part=2), seq=30),
        ),
        (
            "control_stop",
            "The sender is going away.",
            _ctrl(Stop(reason="shutdown")),
        ),
        (
            "control_stop_empty",
            "Stop with an empty reason.",
            _ctrl(Stop()),
        ),
        (
            "control_stop_unicode",
            "Stop whose reason is non-ASCII.",
            _ctrl(Stop(reason="Not-Aus gedrückt ⛔")),
        ),
        (
            "control_explanation_decision",
            (
                "Robot -> listener: a GEP decision explained (parse, probability over time, "
                "next symbol, rejected alternative, per-finger pressure and colour)."
            ),
            _ctrl(_EXPLANATION_FULL, seq=41),
        ),
        (
            "control_explanation_action",
            "Robot -> listener: the response handed to the arm (threshold decoder, no parse).",
            _ctrl(
                Explanation(
                    event="action",
                    t_s=12.5,
                    n=2,
                    decoder="threshold",
                    gesture="grab",
                    action="grab response (ProMP, 2000 steps)",
                    reason="decision #1",
                    pressure=(0.0, 1.0, 0.5, 0.25, 0.0),
                    colour=("#00ff00", "#ff0000", "#808000", "#40bf00", "#00ff00"),
                ),
                seq=42,
            ),
        ),
    ]


#: A status answer in three numbered parts (answer 42): security and loss first, the
#: zero last; part 1 counts the 3 counters it does not carry (counters_omitted).
STATUS_PARTS: Final[tuple[Status, ...]] = (
    Status(
        uptime_s=3600.25,
        counters={
            "control_rx_bad_bad_trailer": 3,
            "drop_replay": 1,
            "tap_zenoh_dropped": 12,
            "counters_omitted": 3,
        },
        answer=42,
        part=1,
        parts=3,
        total=6,
    ),
    Status(
        uptime_s=3600.25,
        counters={"frames_sent": 313_200, "glove_rate_hz": 86.96},
        answer=42,
        part=2,
        parts=3,
        total=6,
    ),
    Status(uptime_s=3600.25, counters={"subscribers": 0}, answer=42, part=3, parts=3, total=6),
)

_PART_NOTES: Final[dict[int, str]] = {
    1: "security and loss counters first, and counters_omitted (the 3 it lacks)",
    2: "the other non-zero counters",
    3: "the zero-valued counter, ranked last",
}


_EXPLANATION_FULL: Final = Explanation(
    event="decision",
    t_s=1234.5678,
    n=1,
    decoder="gep",
    gesture="wave",
    prob=0.987,
    history=(0.012, 0.25, 0.5, 0.75, 0.9, 0.987),
    parse=("stand", "wave"),
    next={"stand": 1.0, "wave": 0.0, "grab": 0.0},
    action="",
    reason="parse [stand wave]: p(wave | frames, grammar) = 0.987 >= 0.8 for 69 ms",
    rejected=("grab (model 0.61): ungrammatical after [stand wave]",),
    pressure=(0.1, 0.2, 0.0, 0.875, 1.0),
    colour=("#1ae600", "#33cc00", "#00ff00", "#df2000", "#ff0000"),
)


def _body_of_size(target: int, base: dict[str, Any]) -> bytes:
    """A msgpack map of exactly ``target`` bytes: ``base`` plus padding keys."""
    body = dict(base)
    i = 0
    while len(_pack(body)) < target:
        key = f"pad{i}"
        body[key] = ""
        missing = target - len(_pack(body))
        # A str of n bytes costs n+1 (fixstr, n<32) or n+2 (str8, n<256) bytes.
        n = max(0, min(200, missing))
        body[key] = "x" * n
        while len(_pack(body)) > target and n > 0:
            n -= 1
            body[key] = "x" * n
        i += 1
    packed = _pack(body)
    assert len(packed) == target, (len(packed), target)
    return packed


def _noncanonical_controls() -> list[tuple[str, str, bytes, ControlDatagram]]:
    """Valid CONTROLs that ``encode_control`` does not write but decoders accept."""
    out: list[tuple[str, str, bytes, ControlDatagram]] = []

    def add(name: str, description: str, body: bytes, msg: ControlMessage) -> None:
        dgram = _ctrl(msg)
        out.append(
            (
                name,
                description,
                control_raw(body, session_id=dgram.session_id, seq=dgram.seq),
                dgram,
            )
        )

    add(
        "control_explanation_minimal",
        "Explanation with only its required fields (event, t_s, n).",
        _pack({"type": "explanation", "event": "done", "t_s": 3.25, "n": 9}),
        Explanation(event="done", t_s=3.25, n=9),
    )
    add(
        "control_explanation_int_numbers",
        "Explanation numbers written as integers (history, next, pressure): read as doubles.",
        _pack(
            {
                "type": "explanation",
                "event": "decision",
                "t_s": 7,
                "n": 3,
                "prob": 1,
                "history": [0, 1],
                "next": {"stand": 1},
                "pressure": [0, 1, 0, 0, 0],
            }
        ),
        Explanation(
            event="decision",
            t_s=7.0,
            n=3,
            prob=1.0,
            history=(0.0, 1.0),
            next={"stand": 1.0},
            pressure=(0.0, 1.0, 0.0, 0.0, 0.0),
        ),
    )
    add(
        "control_subscribe_defaults",
        "Optional fields may be absent: subscribe without a name.",
        _pack({"type": "subscribe", "lease_ms": 500}),
        Subscribe(lease_ms=500),
    )
    add(
        "control_hello_defaults",
        "Hello with only its required fields; the rest take their defaults.",
        _pack({"type": "hello", "software": "hrc", "markers": ["a", "b"]}),
        Hello(software="hrc", markers=("a", "b")),
    )
    add(
        "control_key_order",
        '"type" need not be the first key.',
        _pack({"t1_ns": 5, "id": 3, "type": "ping"}),
        Ping(id=3, t1_ns=5),
    )
    add(
        "control_unknown_keys",
        "Unknown keys are ignored, whatever their value (here nested to depth 4).",
        _pack(
            {
                "type": "ping",
                "id": 1,
                "t1_ns": 2,
                "future": {"a": [1, 2]},
                "note": "ignored",
                "blob": b"\x00\xff",
            }
        ),
        Ping(id=1, t1_ns=2),
    )
    # id as uint64 (0xcf), t1_ns as uint32 (0xce): any msgpack int width is legal.
    add(
        "control_wide_ints",
        "Integers in wider encodings than needed (uint64 for 1, uint8 for 5) decode "
        "to the same values.",
        b"\x83\xa4type\xa4ping\xa2id\xcf" + struct.pack(">Q", 1) + b"\xa5t1_ns\xcc\x05",
        Ping(id=1, t1_ns=5),
    )
    add(
        "control_str8_type",
        'The "type" string in a str8 (0xd9) encoding instead of fixstr.',
        b"\x81\xa4type\xd9\x0estatus_request",
        StatusRequest(),
    )
    add(
        "control_float32_number",
        "A number field sent as msgpack float32 (0xca) decodes to that value.",
        b"\x82\xa4type\xa6status\xa8uptime_s\xca" + struct.pack(">f", 2.5),
        Status(uptime_s=2.5),
    )
    add(
        "control_status_part_defaults",
        "A status that writes its part fields at their defaults (one part of one): the"
        " encoder leaves them out, decoders accept them.",
        _pack({"type": "status", "uptime_s": 1.0, "answer": 0, "part": 1, "parts": 1, "total": 0}),
        Status(uptime_s=1.0),
    )
    add(
        "control_int_for_number",
        "An integer where a number is expected is accepted (uptime_s = 12 -> 12.0).",
        _pack({"type": "status", "uptime_s": 12}),
        Status(uptime_s=12.0),
    )
    add(
        "control_depth_4",
        "An unknown key nested to exactly the depth limit (map/map/map/scalar).",
        _pack({"type": "stop", "x": {"y": {"z": 1}}}),
        Stop(),
    )
    add(
        "control_body_max",
        f"A body of exactly {CONTROL_MAX_BODY} bytes (the limit), padded with unknown keys.",
        _body_of_size(CONTROL_MAX_BODY, {"type": "stop", "reason": "full"}),
        Stop(reason="full"),
    )
    add(
        "control_map_64_keys",
        "A body map with 64 keys (the map limit): type, reason and 62 unknown keys.",
        _pack({"type": "stop", "reason": "r", **{f"k{i}": i for i in range(62)}}),
        Stop(reason="r"),
    )
    return out


def _invalid_frames(good: bytes) -> list[tuple[str, str, bytes, str]]:
    body = _frame_body(good)

    def patched(offset: int, value: bytes, *, seal: bool = True) -> bytes:
        b = bytearray(body)
        b[offset : offset + len(value)] = value
        return reseal(b) if seal else bytes(b) + good[BODY_SIZE:]

    def pos(index: int, value: float) -> bytes:
        return patched(_OFF_POSITIONS + 4 * index, struct.pack("<f", value))

    crc_bad = bytearray(good)
    crc_bad[BODY_SIZE] ^= 0x01
    pad_bad = bytearray(good)
    pad_bad[FRAME_SIZE - 1] = 0x01
    markers = struct.unpack_from("<H", body, _OFF_MARKERS)[0]
    return [
        ("empty", "Zero bytes.", b"", "short"),
        ("short_3", "Three bytes: too short to hold the kind byte.", b"HR\x01", "short"),
        ("frame_short", "A FRAME one byte short (123 bytes).", good[:-1], "short"),
        ("frame_header_only", "Only the 6 common header bytes of a FRAME.", good[:6], "short"),
        ("frame_long", "A FRAME with one extra byte (125 bytes).", good + b"\x00", "long"),
        ("frame_bad_magic", 'Magic "HX" instead of "HR".', patched(0, b"HX"), "bad_magic"),
        ("frame_bad_magic_swapped", 'Magic "RH" (byte-swapped).', patched(0, b"RH"), "bad_magic"),
        ("frame_bad_version_0", "Version 0.", patched(_OFF_VERSION, b"\x00"), "bad_version"),
        (
            "frame_bad_version_2",
            "Version 2 (a future version).",
            patched(_OFF_VERSION, b"\x02"),
            "bad_version",
        ),
        ("bad_kind_0", "Kind 0, otherwise a FRAME.", patched(_OFF_KIND, b"\x00"), "bad_kind"),
        ("bad_kind_3", "Kind 3, otherwise a FRAME.", patched(_OFF_KIND, b"\x03"), "bad_kind"),
        ("bad_kind_255", "Kind 255, otherwise a FRAME.", patched(_OFF_KIND, b"\xff"), "bad_kind"),
        (
            "frame_trailer_kind_mac",
            "Trailer kind 1 (MAC) sent to a CRC-32 receiver.",
            patched(_OFF_TRAILER_KIND, b"\x01"),
            "bad_trailer_kind",
        ),
        (
            "frame_trailer_kind_7",
            "Trailer kind 7 (undefined).",
            patched(_OFF_TRAILER_KIND, b"\x07"),
            "bad_trailer_kind",
        ),
        ("frame_bad_crc", "CRC-32 with its lowest bit flipped.", bytes(crc_bad), "bad_trailer"),
        (
            "frame_bad_trailer_padding",
            "Correct CRC-32 but the 4 padding bytes are not zero.",
            bytes(pad_bad),
            "bad_trailer",
        ),
        (
            "frame_corrupt_body",
            "One pressure byte changed after sealing (CRC not updated).",
            patched(48, b"\x63", seal=False),
            "bad_trailer",
        ),
        ("frame_zero_trailer", "A trailer of 8 zero bytes.", bytes(body) + bytes(8), "bad_trailer"),
        (
            "frame_reserved_flag_0x08",
            "Flag bit 3 (reserved) set.",
            patched(_OFF_FLAGS, bytes([body[_OFF_FLAGS] | 0x08])),
            "bad_flags",
        ),
        (
            "frame_reserved_flag_0x80",
            "Flag bit 7 (reserved) set.",
            patched(_OFF_FLAGS, bytes([body[_OFF_FLAGS] | 0x80])),
            "bad_flags",
        ),
        (
            "frame_reserved_bytes",
            "Reserved bytes 54..55 not zero.",
            patched(_OFF_RESERVED, b"\x00\x01"),
            "bad_reserved",
        ),
        ("frame_nan_position", "Thumb x is a quiet NaN.", pos(0, math.nan), "bad_position"),
        (
            "frame_nan_payload_position",
            "Ring z is a NaN with a payload (0x7fa00001).",
            patched(_OFF_POSITIONS + 4 * 11, b"\x01\x00\xa0\x7f"),
            "bad_position",
        ),
        ("frame_inf_position", "Index y is +infinity.", pos(4, math.inf), "bad_position"),
        ("frame_neg_inf_position", "Pinky z is -infinity.", pos(14, -math.inf), "bad_position"),
        (
            "frame_session_zero",
            "Session id 0 (reserved).",
            patched(_OFF_SESSION, bytes(4)),
            "bad_session",
        ),
        (
            "frame_marker_state_3_thumb",
            "Thumb marker state 3 (undefined).",
            patched(_OFF_MARKERS, struct.pack("<H", (markers & ~0x3) | 0x3)),
            "bad_markers",
        ),
        (
            "frame_marker_state_3_pinky",
            "Pinky marker state 3 (undefined).",
            patched(_OFF_MARKERS, struct.pack("<H", (markers & ~0x300) | 0x300)),
            "bad_markers",
        ),
        (
            "frame_marker_reserved_bits",
            "Marker word bit 10 (reserved) set.",
            patched(_OFF_MARKERS, struct.pack("<H", markers | 0x400)),
            "bad_markers",
        ),
        (
            "frame_marker_word_ffff",
            "Marker word 0xffff.",
            patched(_OFF_MARKERS, b"\xff\xff"),
            "bad_markers",
        ),
    ]


def _invalid_controls() -> list[tuple[str, str, bytes, str]]:
    good = encode_control(_ctrl(Ping(id=17, t1_ns=1_000_000_123_456)))
    ping = _pack({"type": "ping", "id": 17, "t1_ns": 1_000_000_123_456})
    head = bytearray(good[:CONTROL_HEADER_SIZE])

    def patched_head(offset: int, value: bytes) -> bytes:
        h = bytearray(head)
        h[offset : offset + len(value)] = value
        return reseal(bytes(h) + ping)

    def body(obj: Any) -> bytes:
        return control_raw(_pack(obj))

    crc_bad = bytearray(good)
    crc_bad[-TRAILER_SIZE] ^= 0x80
    pad_bad = bytearray(good)
    pad_bad[-1] = 0xFF
    deep = {"type": "stop", "x": {"y": {"z": {"w": 1}}}}
    deep_empty = {"type": "stop", "x": {"y": {"z": {"w": []}}}}
    oversized = _body_of_size(CONTROL_MAX_BODY + 1, {"type": "stop"})
    return [
        ("control_short", "A CONTROL of 23 bytes (the minimum is 24).", good[:23], "short"),
        (
            "control_header_only",
            "A 16-byte CONTROL header with no trailer.",
            good[:CONTROL_HEADER_SIZE],
            "short",
        ),
        (
            "control_truncated",
            "The last byte is missing: shorter than the header says.",
            good[:-1],
            "short",
        ),
        (
            "control_body_len_too_big",
            "body_len is one more than the body present.",
            control_raw(ping, body_len=len(ping) + 1),
            "short",
        ),
        (
            "control_body_len_too_small",
            "body_len is one less than the body present.",
            control_raw(ping, body_len=len(ping) - 1),
            "long",
        ),
        ("control_extra_byte", "One byte appended after the trailer.", good + b"\x00", "long"),
        ("control_bad_magic", 'Magic "hr" (lower case).', patched_head(0, b"hr"), "bad_magic"),
        ("control_bad_version", "Version 2.", patched_head(_OFF_VERSION, b"\x02"), "bad_version"),
        (
            "control_trailer_kind_mac",
            "Trailer kind 1 (MAC) sent to a CRC-32 receiver.",
            patched_head(_OFF_TRAILER_KIND, b"\x01"),
            "bad_trailer_kind",
        ),
        (
            "control_bad_flags",
            "CONTROL flags must be 0; here 0x01.",
            patched_head(_OFF_FLAGS, b"\x01"),
            "bad_flags",
        ),
        (
            "control_bad_flags_0x80",
            "CONTROL flags 0x80.",
            patched_head(_OFF_FLAGS, b"\x80"),
            "bad_flags",
        ),
        (
            "control_oversized",
            f"body_len {CONTROL_MAX_BODY + 1} (limit {CONTROL_MAX_BODY}), body present, sealed.",
            control_raw(oversized),
            "oversized",
        ),
        (
            "control_oversized_ffff",
            "body_len 65535 with no body present.",
            control_raw(b"", body_len=0xFFFF),
            "oversized",
        ),
        (
            "control_bad_crc",
            "CRC-32 with bit 7 of its first byte flipped.",
            bytes(crc_bad),
            "bad_trailer",
        ),
        (
            "control_bad_trailer_padding",
            "Correct CRC-32, padding byte 0xff.",
            bytes(pad_bad),
            "bad_trailer",
        ),
        (
            "control_corrupt_body",
            "A body byte changed after sealing.",
            good[: CONTROL_HEADER_SIZE + 2] + b"X" + good[CONTROL_HEADER_SIZE + 3 :],
            "bad_trailer",
        ),
        (
            "control_empty_body",
            "body_len 0: no msgpack object at all.",
            control_raw(b""),
            "bad_msgpack",
        ),
        (
            "control_truncated_msgpack",
            "A map announcing 3 pairs whose last value is cut off.",
            control_raw(b"\x83" + ping[1:-9]),
            "bad_msgpack",
        ),
        (
            "control_reserved_byte_0xc1",
            "The never-used msgpack byte 0xc1.",
            control_raw(b"\xc1"),
            "bad_msgpack",
        ),
        (
            "control_trailing_bytes",
            "A complete map followed by one more byte.",
            control_raw(ping + b"\xc0"),
            "bad_msgpack",
        ),
        (
            "control_body_not_map",
            "The body is an array, not a map.",
            control_raw(_pack(["ping", 1, 2])),
            "bad_msgpack",
        ),
        ("control_body_scalar", "The body is the integer 1.", control_raw(b"\x01"), "bad_msgpack"),
        (
            "control_invalid_utf8",
            "A str whose bytes are not UTF-8.",
            control_raw(b"\x82\xa4type\xa4stop\xa6reason\xa2\xc3\x28"),
            "bad_msgpack",
        ),
        (
            "control_str_257",
            "A str of 257 bytes (limit 256).",
            body({"type": "stop", "reason": "r" * 257}),
            "bad_msgpack",
        ),
        (
            "control_bin_257",
            "A bin of 257 bytes (limit 256) under an unknown key.",
            body({"type": "stop", "blob": b"\x00" * 257}),
            "bad_msgpack",
        ),
        (
            "control_array_65",
            "An array of 65 entries (limit 64).",
            body({"type": "hello", "software": "s", "markers": ["m"] * 65}),
            "bad_msgpack",
        ),
        (
            "control_map_65",
            "A map of 65 pairs (limit 64).",
            body({"type": "stop", **{f"k{i}": 0 for i in range(64)}}),
            "bad_msgpack",
        ),
        (
            "control_ext",
            "A msgpack ext value (fixext1); ext types are not allowed.",
            control_raw(b"\x82\xa4type\xa4stop\xa1x\xd4\x01\x00"),
            "bad_msgpack",
        ),
        (
            "control_timestamp_ext",
            "A msgpack timestamp (ext -1); ext types are not allowed.",
            control_raw(b"\x82\xa4type\xa4stop\xa1t\xd6\xff\x00\x00\x00\x01"),
            "bad_msgpack",
        ),
        (
            "control_int_key",
            "A map key that is an integer (keys must be str).",
            control_raw(b"\x82\xa4type\xa4stop\x01\x02"),
            "bad_msgpack",
        ),
        ("control_too_deep", "Nesting depth 5: map/map/map/map/scalar.", body(deep), "too_deep"),
        (
            "control_too_deep_empty",
            "Nesting depth 5 reached by an empty array.",
            body(deep_empty),
            "too_deep",
        ),
        (
            "control_unknown_type",
            'Unknown message type "reboot".',
            body({"type": "reboot"}),
            "bad_message_type",
        ),
        (
            "control_type_case",
            'Message types are case-sensitive: "PING".',
            body({"type": "PING", "id": 1, "t1_ns": 2}),
            "bad_message_type",
        ),
        ("control_missing_type", 'No "type" key.', body({"id": 1, "t1_ns": 2}), "bad_message_type"),
        ("control_type_not_str", '"type" is an integer.', body({"type": 1}), "bad_message_type"),
        (
            "control_type_bin",
            '"type" is a bin, not a str.',
            body({"type": b"ping"}),
            "bad_message_type",
        ),
        (
            "control_missing_field",
            "Ping without its required t1_ns.",
            body({"type": "ping", "id": 1}),
            "missing_field",
        ),
        (
            "control_subscribe_missing_lease",
            "Subscribe without lease_ms.",
            body({"type": "subscribe", "name": "r"}),
            "missing_field",
        ),
        (
            "control_hello_missing_markers",
            "Hello without markers.",
            body({"type": "hello", "software": "hrc"}),
            "missing_field",
        ),
        (
            "control_wrong_field_type",
            "Ping id is a str.",
            body({"type": "ping", "id": "17", "t1_ns": 2}),
            "bad_field",
        ),
        (
            "control_negative_int",
            "Subscribe lease_ms is -1 (must be unsigned).",
            body({"type": "subscribe", "lease_ms": -1}),
            "bad_field",
        ),
        (
            "control_bool_for_int",
            "Ping id is true (bool is not an integer).",
            body({"type": "ping", "id": True, "t1_ns": 2}),
            "bad_field",
        ),
        (
            "control_float_for_int",
            "Ping t1_ns is 2.0 (a float is not an integer).",
            body({"type": "ping", "id": 1, "t1_ns": 2.0}),
            "bad_field",
        ),
        (
            "control_nil_for_str",
            "Stop reason is nil.",
            body({"type": "stop", "reason": None}),
            "bad_field",
        ),
        (
            "control_str_for_number",
            "Status uptime_s is a str.",
            body({"type": "status", "uptime_s": "1"}),
            "bad_field",
        ),
        (
            "control_markers_not_str",
            "Hello markers holds an integer.",
            body({"type": "hello", "software": "s", "markers": ["a", 2]}),
            "bad_field",
        ),
        (
            "control_markers_not_array",
            "Hello markers is a str.",
            body({"type": "hello", "software": "s", "markers": "thumb"}),
            "bad_field",
        ),
        (
            "control_counters_nested",
            "A status counter whose value is an array.",
            body({"type": "status", "uptime_s": 1.0, "counters": {"a": [1]}}),
            "bad_field",
        ),
        (
            "control_counters_not_map",
            "Status counters is an array.",
            body({"type": "status", "uptime_s": 1.0, "counters": [1, 2]}),
            "bad_field",
        ),
        (
            "control_status_part_over_parts",
            "Status part 3 of an answer in 2 parts.",
            body({"type": "status", "uptime_s": 1.0, "answer": 7, "part": 3, "parts": 2}),
            "bad_field",
        ),
        (
            "control_status_part_zero",
            "Status part 0 (parts are numbered from 1).",
            body({"type": "status", "uptime_s": 1.0, "answer": 7, "part": 0, "parts": 2}),
            "bad_field",
        ),
        (
            "control_status_parts_over_max",
            "Status answer in 9 parts (at most 8).",
            body({"type": "status", "uptime_s": 1.0, "answer": 7, "part": 1, "parts": 9}),
            "bad_field",
        ),
        (
            "control_status_parts_not_uint",
            "Status parts is a str.",
            body({"type": "status", "uptime_s": 1.0, "answer": 7, "part": 1, "parts": "2"}),
            "bad_field",
        ),
        (
            "control_status_request_part_over_max",
            "A status_request for part 9 (answers have at most 8).",
            body({"type": "status_request", "answer": 7, "part": 9}),
            "bad_field",
        ),
        (
            "control_explanation_missing_n",
            "Explanation without its record number n.",
            body({"type": "explanation", "event": "decision", "t_s": 1.0}),
            "missing_field",
        ),
        (
            "control_explanation_history_str",
            "Explanation history holds a str.",
            body(
                {
                    "type": "explanation",
                    "event": "decision",
                    "t_s": 1.0,
                    "n": 1,
                    "history": [0.5, "x"],
                }
            ),
            "bad_field",
        ),
        (
            "control_explanation_next_nested",
            "Explanation next maps a class to an array.",
            body(
                {
                    "type": "explanation",
                    "event": "decision",
                    "t_s": 1.0,
                    "n": 1,
                    "next": {"stand": [1.0]},
                }
            ),
            "bad_field",
        ),
        (
            "control_explanation_pressure_nan",
            "Explanation pressure holds NaN.",
            body(
                {
                    "type": "explanation",
                    "event": "decision",
                    "t_s": 1.0,
                    "n": 1,
                    "pressure": [0.5, math.nan],
                }
            ),
            "bad_field",
        ),
        (
            "control_explanation_colour_not_str",
            "Explanation colour holds an integer.",
            body({"type": "explanation", "event": "action", "t_s": 1.0, "n": 1, "colour": [65280]}),
            "bad_field",
        ),
    ]


# ----------------------------------------------------------------- MAC-trailed (4.2)


def _mac_fields() -> dict[str, Any]:
    """What a decoder needs to verify a MAC vector: the published test-only key."""
    return {"mac_key_id": TEST_MAC_KEY_ID, "mac_key": TEST_MAC_KEY.hex()}


def _mac_vectors() -> list[Vector]:
    """FRAME and CONTROL sealed with the test key, and one with a wrong tag."""
    out: list[Vector] = []
    frame = _frame()
    desc = (
        "frame_typical sealed with the published test-only MAC key (id 1, bytes 00..1f):"
        " trailer kind 1, trailer = key id + 7-byte HMAC-SHA256 tag (SPEC.md 4.2)."
    )
    data = encode_frame(frame, TEST_MAC)
    expected = frame_json(frame, data, desc, TrailerKind.MAC) | _mac_fields()
    out.append(Vector("frame_mac_typical", desc, data, expected))
    dgram = _ctrl(Subscribe(lease_ms=2000, name="robot-1"))
    desc = "control_subscribe sealed with the published test-only MAC key (id 1)."
    data = encode_control(dgram, TEST_MAC)
    expected = control_json(dgram, data, desc, canonical=True, trailer_kind=TrailerKind.MAC)
    out.append(Vector("control_mac_subscribe", desc, data, expected | _mac_fields()))
    bad = bytearray(encode_frame(frame, TEST_MAC))
    bad[-1] ^= 0x01
    desc = (
        "frame_mac_typical with the last tag bit flipped: bad_trailer for a receiver"
        " holding the test key (without the key a decoder cannot tell)."
    )
    expected = invalid_json("bad_trailer", desc) | _mac_fields()
    out.append(Vector("frame_mac_bad_tag", desc, bytes(bad), expected))
    return out


# ------------------------------------------------------------------------- generation


def generate() -> list[Vector]:
    """Every golden vector, in a fixed order."""
    vectors: list[Vector] = []
    for name, desc, frame in _valid_frames():
        data = encode_frame(frame)
        vectors.append(Vector(name, desc, data, frame_json(frame, data, desc)))
    for name, desc, dgram in _valid_controls():
        data = encode_control(dgram)
        vectors.append(Vector(name, desc, data, control_json(dgram, data, desc, canonical=True)))
    for name, desc, data, dgram in _noncanonical_controls():
        vectors.append(Vector(name, desc, data, control_json(dgram, data, desc, canonical=False)))
    good_frame = encode_frame(_frame())
    for name, desc, data, reason in [*_invalid_frames(good_frame), *_invalid_controls()]:
        vectors.append(Vector(name, desc, data, invalid_json(reason, desc)))
    vectors.extend(_mac_vectors())
    names = [v.name for v in vectors]
    if len(set(names)) != len(names):  # pragma: no cover - generator bug
        raise AssertionError("duplicate vector names")
    return vectors


def _json_text(obj: dict[str, Any]) -> str:
    return json.dumps(obj, indent=2, ensure_ascii=False) + "\n"


def _md_cell(text: str) -> str:
    return text.replace("|", "\\|")


_README_HEAD: Final = """\
# Golden vectors for the hrc wire protocol v1

Generated by `python -m hrc.wire.vectors --write protocol/vectors` from
`hrc/wire/vectors.py`; do not edit by hand (`--check` fails on any drift).
The protocol itself is specified in [`../SPEC.md`](../SPEC.md).

Every vector is a pair of files:

* `NAME.bin` -- the exact bytes of one UDP payload (one datagram).
* `NAME.json` -- what a conforming decoder must make of it (UTF-8 JSON).

A conforming implementation should, for every pair: decode `NAME.bin`; if the
JSON says `"valid": true` the decode must succeed and give every value listed,
otherwise it must fail with the DecodeError reason in `"reason"` (SPEC.md
section 7). Each invalid vector has one defect and every check before it
passes (in particular the trailer is correct unless the trailer is the
defect); the one exception, `control_oversized_ffff`, also lacks the body it
announces and is `oversized` because SPEC.md section 7 checks `body_len`
before the length. An encoder should reproduce `NAME.bin` byte for byte from
the decoded values when `"canonical": true`.

## JSON fields

Common to every file: `valid` (bool), `description` (text for humans).

Invalid vectors: `reason` -- the reason token (`short`, `long`, `bad_magic`,
`bad_version`, `bad_kind`, `bad_trailer_kind`, `bad_trailer`, `bad_flags`,
`bad_reserved`, `bad_position`, `bad_session`, `bad_markers`, `oversized`,
`bad_msgpack`, `too_deep`, `bad_message_type`, `missing_field`, `bad_field`).

Valid vectors:

| key | meaning |
|---|---|
| `kind` | `"frame"` or `"control"` |
| `size` | datagram length in bytes |
| `canonical` | whether the reference encoder writes exactly these bytes for these values |
| `version`, `flags`, `trailer_kind` | header bytes 2, 4 and 5 as integers |
| `session_id`, `seq` | header u32 fields |
| `trailer` | the 8 trailer bytes, lower-case hex |

MAC vectors (`*_mac_*`, trailer kind 1, SPEC.md section 4.2) also carry
`mac_key_id` and `mac_key` (hex): the published, **test-only** key a decoder
verifies them with (never deploy it). `frame_mac_bad_tag` is `bad_trailer`
only for a decoder holding that key; without a key a MAC cannot be checked.

FRAME only:

| key | meaning |
|---|---|
| `flag_names` | the set flag bits by name (`MOCAP_NONE`, `MOCAP_STALE`, `GLOVE_RESYNC`) |
| `marker_word` | the u16 marker-state word as an integer |
| `marker_states` | per finger: `seen`, `extrapolated` or `lost` |
| `t_send_ns`, `t_glove_ns`, `t_mocap_ns` | u64 times, ns |
| `mocap_frame`, `glove_counter` | u32 counters |
| `pressures` | per finger, u8 |
| `glove_missed` | u8 |
| `positions` | per finger, `{"x", "y", "z"}` in mm |

CONTROL only:

| key | meaning |
|---|---|
| `body_len` | header u16 body length |
| `type` | the message type (the body's `"type"` value) |
| `fields` | every field of the message type, defaults filled in (see below) |
| `body` | the msgpack body, lower-case hex |

`fields` lists every field of the message type (SPEC.md section 5) with the
value a decoder yields: absent optional fields take their defaults, unknown
body keys are not listed, `markers` is an array of str and `counters` a map.

`control_status_part_1_of_3` .. `_3_of_3` are the three parts of one status
answer (SPEC.md 5.3): joined, they are one status with the six counters of
parts 1 to 3 in that order (part 1's `counters_omitted` is not a counter of the
answer, and no counters are left over).

## Numbers

* Integers are exact JSON integers. Some exceed 2^53 (u64 maxima such as
  `18446744073709551615`, and `-9223372036854775808`): parse them with a
  64-bit-exact JSON reader (not as IEEE doubles).
* FRAME positions are float32 on the wire. The JSON value is that float32
  widened to a double and printed as the shortest decimal that round-trips the
  double (Python `repr`); converting the JSON number to double and then to
  float32 gives back the exact wire value. `-0.0` is negative zero.
* CONTROL numbers (`uptime_s`, `glove_rate_hz`, `mocap_rate_hz`, float
  counters) are doubles, printed the same way. A number sent as an integer is
  listed as a float (`12.0`).
* Golden vectors never carry NaN or infinity in a valid datagram.

## Vectors
"""


def render_readme(vectors: Sequence[Vector]) -> str:
    lines = [_README_HEAD]
    lines.append("| name | kind | expected | description |")
    lines.append("|---|---|---|---|")
    for v in vectors:
        if v.valid:
            kind = str(v.expected["kind"])
            expected = "valid" + ("" if v.expected["canonical"] else " (non-canonical)")
        else:
            kind = "?" if len(v.data) < 4 else {1: "frame", 2: "control"}.get(v.data[3], "?")
            expected = f"`{v.reason}`"
        lines.append(f"| `{v.name}` | {kind} | {expected} | {_md_cell(v.description)} |")
    valid = sum(v.valid for v in vectors)
    lines.append("")
    lines.append(f"{len(vectors)} vectors: {valid} valid, {len(vectors) - valid} invalid.")
    return "\n".join(lines) + "\n"


def render(vectors: Iterable[Vector] | None = None) -> dict[str, bytes]:
    """File name -> content, for every file the vector directory holds."""
    vs = list(generate() if vectors is None else vectors)
    files: dict[str, bytes] = {}
    for v in vs:
        files[f"{v.name}.bin"] = v.data
        files[f"{v.name}.json"] = _json_text(v.expected).encode("utf-8")
    files["README.md"] = render_readme(vs).encode("utf-8")
    return files


def _managed(directory: Path) -> set[str]:
    """Files in ``directory`` the generator owns (vectors and the README)."""
    if not directory.is_dir():
        return set()
    return {
        p.name
        for p in directory.iterdir()
        if p.is_file() and (p.suffix in (".bin", ".json") or p.name == "README.md")
    }


def write(directory: Path) -> list[str]:
    """Write every file into ``directory`` and delete stale vectors; names written."""
    directory.mkdir(parents=True, exist_ok=True)
    files = render()
    for stale in sorted(_managed(directory) - files.keys()):
        (directory / stale).unlink()
    for name, content in files.items():
        path = directory / name
        if not path.exists() or path.read_bytes() != content:
            path.write_bytes(content)
    return sorted(files)


def check(directory: Path) -> list[str]:
    """Differences between ``directory`` and the generator; empty when in sync."""
    files = render()
    problems = []
    on_disk = _managed(directory)
    for name in sorted(files.keys() - on_disk):
        problems.append(f"missing: {name}")
    for name in sorted(on_disk - files.keys()):
        problems.append(f"stale: {name}")
    for name in sorted(files.keys() & on_disk):
        if (directory / name).read_bytes() != files[name]:
            problems.append(f"differs: {name}")
    return problems


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m hrc.wire.vectors", description="Golden vectors for wire protocol v1."
    )
    mode = parser.add_mutually_exclusive_group(required=True)
    mode.add_argument(
        "--write",
        metavar="DIR",
        nargs="?",
        const=str(DEFAULT_DIR),
        help=f"(re)generate the files in DIR (default {DEFAULT_DIR})",
    )
    mode.add_argument(
        "--check",
        metavar="DIR",
        nargs="?",
        const=str(DEFAULT_DIR),
        help="verify the files in DIR equal the generator's output",
    )
    mode.add_argument("--list", action="store_true", help="print the vector names and reasons")
    args = parser.parse_args(argv)
    if args.list:
        for v in generate():
            print(f"{v.name}\t{'valid' if v.valid else v.reason}")
        return 0
    if args.write is not None:
        names = write(Path(args.write))
        print(f"wrote {len(names)} files to {args.write}")
        return 0
    problems = check(Path(args.check))
    for p in problems:
        print(p, file=sys.stderr)
    if problems:
        print(f"{len(problems)} problem(s); regenerate with --write", file=sys.stderr)
        return 1
    print(f"{args.check}: in sync")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
