"""Golden vectors (protocol/vectors) against the codec, plus property tests."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import re
import struct
import subprocess
import sys
from pathlib import Path
from typing import Any

import msgpack
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from hrc.errors import DecodeError
from hrc.fingers import FINGERS, N_FINGERS
from hrc.wire import (
    CRC32,
    ControlDatagram,
    FrameDatagram,
    FrameFlags,
    Hello,
    MacTrailer,
    MarkerState,
    Ping,
    Pong,
    Status,
    StatusRequest,
    Stop,
    Subscribe,
    Trailer,
    Unsubscribe,
    decode_datagram,
    encode_control,
    encode_frame,
)
from hrc.wire import vectors as vmod
from hrc.wire.constants import CONTROL_HEADER_SIZE, CONTROL_MAX_BODY, TRAILER_SIZE

REPO = Path(__file__).resolve().parents[1]
VECTOR_DIR = REPO / "protocol" / "vectors"
NAMES = sorted(p.stem for p in VECTOR_DIR.glob("*.bin"))
AXES = ("x", "y", "z")

ALL_REASONS = {
    "short",
    "long",
    "bad_magic",
    "bad_version",
    "bad_kind",
    "bad_trailer_kind",
    "bad_trailer",
    "bad_flags",
    "bad_reserved",
    "bad_position",
    "bad_session",
    "bad_markers",
    "oversized",
    "bad_msgpack",
    "too_deep",
    "bad_message_type",
    "missing_field",
    "bad_field",
}
ALL_TYPES = {
    "subscribe",
    "unsubscribe",
    "hello",
    "ping",
    "pong",
    "status_request",
    "status",
    "stop",
    "explanation",
}


#: Extra keys of the MAC vectors (SPEC.md 4.2): the published test-only key.
MAC_KEYS = {"mac_key_id", "mac_key"}


def trailer_of(expected: dict[str, Any]) -> Trailer:
    """The test key for a MAC vector, CRC-32 for the others."""
    if "mac_key" in expected:
        return MacTrailer({expected["mac_key_id"]: bytes.fromhex(expected["mac_key"])}, 1)
    return CRC32


def load(name: str) -> tuple[bytes, dict[str, Any]]:
    data = (VECTOR_DIR / f"{name}.bin").read_bytes()
    expected = json.loads((VECTOR_DIR / f"{name}.json").read_text(encoding="utf-8"))
    return data, expected


def all_vectors() -> list[tuple[str, bytes, dict[str, Any]]]:
    return [(n, *load(n)) for n in NAMES]


def same_float(a: float, b: float) -> bool:
    """Bit-identical as doubles (so -0.0 != 0.0)."""
    return struct.pack("<d", a) == struct.pack("<d", b)


# ----------------------------------------------------------------- files on disk


def test_vector_dir_is_populated() -> None:
    assert len(NAMES) >= 100
    jsons = {p.stem for p in VECTOR_DIR.glob("*.json")}
    assert jsons == set(NAMES)
    assert (VECTOR_DIR / "README.md").is_file()


def test_check_mode_passes() -> None:
    assert vmod.check(VECTOR_DIR) == []
    assert vmod.main(["--check", str(VECTOR_DIR)]) == 0


def test_check_mode_cli() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "hrc.wire.vectors", "--check", str(VECTOR_DIR)],
        capture_output=True,
        text=True,
        check=False,
        cwd=REPO,
    )
    assert proc.returncode == 0, proc.stderr


def test_check_mode_detects_drift(tmp_path: Path) -> None:
    vmod.write(tmp_path)
    assert vmod.check(tmp_path) == []
    (tmp_path / "frame_minimal.bin").write_bytes(b"\x00")
    (tmp_path / "stale_vector.json").write_text("{}")
    (tmp_path / "control_ping.json").unlink()
    problems = vmod.check(tmp_path)
    assert "differs: frame_minimal.bin" in problems
    assert "stale: stale_vector.json" in problems
    assert "missing: control_ping.json" in problems
    assert vmod.main(["--check", str(tmp_path)]) == 1
    vmod.write(tmp_path)
    assert vmod.check(tmp_path) == []
    assert not (tmp_path / "stale_vector.json").exists()


def test_generator_is_deterministic() -> None:
    assert vmod.render() == vmod.render()


# ------------------------------------------------------------------ coverage


def test_vectors_cover_the_edge_cases() -> None:
    vs = all_vectors()
    reasons = {e["reason"] for _, _, e in vs if not e["valid"]}
    assert reasons == ALL_REASONS
    types = {e["type"] for _, _, e in vs if e["valid"] and e["kind"] == "control"}
    assert types == ALL_TYPES
    frames = [e for _, _, e in vs if e["valid"] and e["kind"] == "frame"]
    for finger in FINGERS:
        states = {f["marker_states"][finger] for f in frames}
        assert states == {"seen", "extrapolated", "lost"}, finger
        assert {f["pressures"][finger] for f in frames} >= {0, 255}
    flag_bits = {n for f in frames for n in f["flag_names"]}
    assert flag_bits == {f.name for f in FrameFlags if f.value}
    assert any(f["flags"] == 0x07 for f in frames)
    assert any(f["t_send_ns"] == 2**64 - 1 and f["session_id"] == 2**32 - 1 for f in frames)
    floats = [v for f in frames for p in f["positions"].values() for v in p.values()]
    assert any(v < -1e30 for v in floats)
    assert any(v > 1e38 for v in floats)
    assert any(v == 0 and math.copysign(1, v) < 0 for v in floats)
    controls = [e for _, _, e in vs if e["valid"] and e["kind"] == "control"]
    assert any(
        any(ord(c) > 0xFFFF for c in json.dumps(c["fields"], ensure_ascii=False)) for c in controls
    )
    # Each invalid vector fails for its own reason, so the files must not repeat bytes.
    datas = [d for _, d, _ in vs]
    assert len(set(datas)) == len(datas)


# ------------------------------------------------------------- decode vs JSON


def frame_as_json(frame: FrameDatagram, data: bytes) -> dict[str, Any]:
    word = struct.unpack_from("<H", data, 6)[0]
    return {
        "kind": "frame",
        "size": len(data),
        "version": data[2],
        "flags": int(frame.flags),
        "flag_names": sorted(f.name for f in FrameFlags if f.value and frame.flags & f),
        "trailer_kind": data[5],
        "marker_word": word,
        "marker_states": {
            f: s.name.lower() for f, s in zip(FINGERS, frame.marker_states, strict=True)
        },
        "session_id": frame.session_id,
        "seq": frame.seq,
        "t_send_ns": frame.t_send_ns,
        "t_glove_ns": frame.t_glove_ns,
        "t_mocap_ns": frame.t_mocap_ns,
        "mocap_frame": frame.mocap_frame,
        "glove_counter": frame.glove_counter,
        "pressures": dict(zip(FINGERS, frame.pressures, strict=True)),
        "glove_missed": frame.glove_missed,
        "trailer": frame.trailer.hex(),
    }


@pytest.mark.parametrize("name", NAMES)
def test_vector_decodes_as_stated(name: str) -> None:
    data, expected = load(name)
    trailer = trailer_of(expected)
    if not expected["valid"]:
        assert set(expected) - MAC_KEYS == {"valid", "reason", "description"}
        with pytest.raises(DecodeError) as info:
            decode_datagram(data, trailer)
        assert info.value.reason == expected["reason"], info.value
        return

    decoded = decode_datagram(data, trailer)
    assert expected["size"] == len(data)
    if expected["kind"] == "frame":
        assert isinstance(decoded, FrameDatagram)
        got = frame_as_json(decoded, data)
        want = {k: expected[k] for k in got}
        want["flag_names"] = sorted(want["flag_names"])
        assert got == want
        for i, finger in enumerate(FINGERS):
            for a, axis in enumerate(AXES):
                exp = expected["positions"][finger][axis]
                # The JSON number is the float32 value itself, exactly.
                assert struct.unpack("<f", struct.pack("<f", exp))[0] == exp
                assert same_float(decoded.positions[3 * i + a], float(exp)), (finger, axis)
        np_pos = decoded.positions_mm()
        assert np_pos.shape == (N_FINGERS, 3)
        if expected["canonical"]:
            assert encode_frame(decoded, trailer) == data
        return

    assert expected["kind"] == "control"
    assert isinstance(decoded, ControlDatagram)
    assert decoded.session_id == expected["session_id"]
    assert decoded.seq == expected["seq"]
    assert data[2] == expected["version"]
    assert data[4] == expected["flags"]
    assert data[5] == expected["trailer_kind"]
    assert struct.unpack_from("<H", data, 6)[0] == expected["body_len"]
    body = data[CONTROL_HEADER_SIZE:-TRAILER_SIZE]
    assert body.hex() == expected["body"]
    assert data[-TRAILER_SIZE:].hex() == expected["trailer"]
    msg = decoded.message
    assert expected["type"] == msg.TYPE
    fields = {f.name: getattr(msg, f.name) for f in dataclasses.fields(msg)}
    assert set(fields) == set(expected["fields"])
    for key, value in fields.items():
        exp = expected["fields"][key]
        if isinstance(value, tuple):
            assert list(value) == exp, key
        elif isinstance(value, float):
            assert isinstance(exp, float), key
            assert same_float(value, exp), key
        elif isinstance(value, dict):
            assert value == exp, key
            for k, v in value.items():  # bool vs int must survive too
                assert type(v) is type(exp[k]), (key, k)
        else:
            assert type(value) is type(exp), key
            assert value == exp, key
    if expected["canonical"]:
        assert encode_control(decoded, trailer) == data


def test_decoder_accepts_memoryview_and_bytearray() -> None:
    for name, data, expected in all_vectors():
        for form in (bytearray(data), memoryview(data)):
            trailer = trailer_of(expected)
            if expected["valid"]:
                assert decode_datagram(form, trailer) == decode_datagram(data, trailer), name
            else:
                with pytest.raises(DecodeError) as info:
                    decode_datagram(form, trailer)
                assert info.value.reason == expected["reason"], name


# ------------------------------------------------------------ property tests

u32 = st.integers(0, 2**32 - 1)
u64 = st.integers(0, 2**64 - 1)
u8 = st.integers(0, 255)
f32s = st.floats(width=32, allow_nan=False, allow_infinity=False)

frames = st.builds(
    FrameDatagram,
    session_id=st.integers(1, 2**32 - 1),
    seq=u32,
    t_send_ns=u64,
    t_glove_ns=u64,
    t_mocap_ns=u64,
    mocap_frame=u32,
    glove_counter=u32,
    pressures=st.tuples(*[u8] * N_FINGERS),
    positions=st.tuples(*[f32s] * 15),
    marker_states=st.tuples(*[st.sampled_from(list(MarkerState))] * N_FINGERS),
    flags=st.integers(0, 7).map(FrameFlags),
    glove_missed=u8,
)


@given(frames)
@settings(max_examples=300, deadline=None)
def test_frame_round_trip(frame: FrameDatagram) -> None:
    data = encode_frame(frame)
    assert len(data) == 124
    back = decode_datagram(data)
    assert back == frame
    assert encode_frame(back) == data


# Short text keeps generated bodies under the 1024-byte limit most of the time.
text = st.text(max_size=24)
numbers = st.floats(allow_nan=False, allow_infinity=False)
scalars = st.one_of(st.integers(-(2**63), 2**64 - 1), numbers, text, st.booleans())
messages = st.one_of(
    st.builds(Subscribe, lease_ms=u64, name=text),
    st.builds(Unsubscribe),
    st.builds(
        Hello,
        software=text,
        markers=st.lists(text, max_size=8).map(tuple),
        units=text,
        frame=text,
        glove_profile=text,
        glove_rate_hz=numbers,
        mocap_source=text,
        mocap_rate_hz=numbers,
        lease_ms=u64,
    ),
    st.builds(Ping, id=u64, t1_ns=u64),
    st.builds(Pong, id=u64, t1_ns=u64, t2_ns=u64, t3_ns=u64),
    st.builds(StatusRequest),
    st.builds(
        Status,
        uptime_s=numbers,
        counters=st.dictionaries(st.text(max_size=16), scalars, max_size=12),
    ),
    st.builds(Stop, reason=text),
)


@given(session=u32, seq=u32, msg=messages)
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_control_round_trip(session: int, seq: int, msg: Any) -> None:
    dgram = ControlDatagram(session_id=session, seq=seq, message=msg)
    try:
        data = encode_control(dgram)
    except ValueError:
        # Only a body over the limit may be refused.
        body = {
            "type": msg.TYPE,
            **{
                f.name: list(v) if isinstance(v := getattr(msg, f.name), tuple) else v
                for f in dataclasses.fields(msg)
            },
        }
        assert len(msgpack.packb(body, use_bin_type=True)) > CONTROL_MAX_BODY
        assume(False)
        return
    back = decode_datagram(data)
    assert back == dgram
    assert encode_control(back) == data


def test_encoders_refuse_out_of_range() -> None:
    ok = FrameDatagram(
        session_id=1,
        seq=0,
        t_send_ns=0,
        t_glove_ns=0,
        t_mocap_ns=0,
        mocap_frame=0,
        glove_counter=0,
        pressures=(0,) * 5,
    )
    for bad in (
        dataclasses.replace(ok, session_id=0),
        dataclasses.replace(ok, seq=2**32),
        dataclasses.replace(ok, t_send_ns=-1),
        dataclasses.replace(ok, pressures=(256, 0, 0, 0, 0)),
        dataclasses.replace(ok, positions=(math.nan,) + (0.0,) * 14),
        dataclasses.replace(ok, positions=(1e39,) + (0.0,) * 14),
        dataclasses.replace(ok, flags=0x08),
    ):
        with pytest.raises(ValueError):
            encode_frame(bad)
    for msg in (Ping(id=2**64, t1_ns=0), Subscribe(lease_ms=0, name="x" * 2000)):
        with pytest.raises(ValueError):
            encode_control(ControlDatagram(1, 1, msg))
    with pytest.raises(ValueError):
        encode_control(ControlDatagram(2**32, 1, Stop()))


# ------------------------------------------------------------------- fuzzing


def decode_only_decode_errors(data: bytes) -> None:
    """Decoding ``data`` either succeeds or raises DecodeError -- nothing else."""
    with contextlib.suppress(DecodeError):
        decode_datagram(data)


@given(st.binary(max_size=1100))
@settings(max_examples=400, deadline=None)
def test_arbitrary_bytes_raise_only_decode_error(data: bytes) -> None:
    decode_only_decode_errors(data)


@given(st.sampled_from([b"HR\x01\x01", b"HR\x01\x02"]), st.binary(max_size=1100))
@settings(max_examples=300, deadline=None)
def test_arbitrary_bytes_after_a_good_prefix(prefix: bytes, rest: bytes) -> None:
    decode_only_decode_errors(prefix + rest)


VALID = [d for _, d, e in all_vectors() if e["valid"]] if VECTOR_DIR.is_dir() else []


def reseal_datagram(data: bytearray) -> bytes:
    """Make the trailer (and a CONTROL's body length) right again after a mutation."""
    if len(data) >= 4 and data[3] == 2 and len(data) >= CONTROL_HEADER_SIZE + TRAILER_SIZE:
        body_len = len(data) - CONTROL_HEADER_SIZE - TRAILER_SIZE
        if body_len <= 0xFFFF:
            data[6:8] = struct.pack("<H", body_len)
    if len(data) > TRAILER_SIZE:
        return vmod.reseal(bytes(data[:-TRAILER_SIZE]))
    return bytes(data)


mutation = st.one_of(
    st.tuples(st.just("flip"), st.integers(0, 2000), st.integers(0, 7)),
    st.tuples(st.just("set"), st.integers(0, 2000), u8),
    st.tuples(st.just("insert"), st.integers(0, 2000), u8),
    st.tuples(st.just("delete"), st.integers(0, 2000), st.just(0)),
    st.tuples(st.just("truncate"), st.integers(0, 2000), st.just(0)),
)


@given(
    base=st.sampled_from(VALID),
    mutations=st.lists(mutation, min_size=1, max_size=6),
    reseal=st.booleans(),
)
@settings(max_examples=500, deadline=None)
def test_mutated_datagrams_raise_only_decode_error(
    base: bytes, mutations: list[tuple[str, int, int]], reseal: bool
) -> None:
    data = bytearray(base)
    for op, pos, val in mutations:
        i = pos % (len(data) + 1)
        if op == "flip" and i < len(data):
            data[i] ^= 1 << val
        elif op == "set" and i < len(data):
            data[i] = val
        elif op == "insert":
            data.insert(i, val)
        elif op == "delete" and i < len(data):
            del data[i]
        elif op == "truncate":
            del data[i:]
    out = reseal_datagram(data) if reseal else bytes(data)
    decode_only_decode_errors(out)


msgpack_values = st.recursive(
    st.one_of(
        st.none(),
        st.booleans(),
        st.integers(-(2**63), 2**64 - 1),
        st.floats(),
        st.text(max_size=40),
        st.binary(max_size=40),
    ),
    lambda children: st.one_of(
        st.lists(children, max_size=6),
        st.dictionaries(st.text(max_size=8), children, max_size=6),
    ),
    max_leaves=20,
)
field_names = st.sampled_from(
    [
        "type",
        "lease_ms",
        "name",
        "software",
        "markers",
        "units",
        "frame",
        "glove_profile",
        "glove_rate_hz",
        "mocap_source",
        "mocap_rate_hz",
        "id",
        "t1_ns",
        "t2_ns",
        "t3_ns",
        "uptime_s",
        "counters",
        "reason",
        "other",
    ]
)


@given(
    type_=st.one_of(st.sampled_from(sorted(ALL_TYPES)), msgpack_values),
    body=st.dictionaries(field_names, msgpack_values, max_size=8),
)
@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_hostile_msgpack_bodies_raise_only_decode_error(type_: Any, body: dict[str, Any]) -> None:
    body = {"type": type_, **body}
    packed = msgpack.packb(body, use_bin_type=True)
    assume(len(packed) <= 0xFFFF)
    decode_only_decode_errors(vmod.control_raw(packed))


# ---------------------------------------------------------- spec consistency


def test_every_codec_reason_has_a_vector_and_is_specified() -> None:
    sources = [REPO / "hrc" / "wire" / n for n in ("__init__.py", "frame.py", "control.py")]
    raised = set()
    for src in sources:
        raised |= set(re.findall(r'DecodeError\(\s*"([a-z_]+)"', src.read_text()))
        raised |= set(re.findall(r'DecodeError\(\s*"([a-z_]+)" if', src.read_text()))
        raised |= set(re.findall(r'else "([a-z_]+)"', src.read_text()))
    assert raised == ALL_REASONS
    spec = (REPO / "protocol" / "SPEC.md").read_text(encoding="utf-8")
    for reason in ALL_REASONS:
        assert f"`{reason}`" in spec, reason


def test_spec_frame_offsets_match_the_struct() -> None:
    spec = (REPO / "protocol" / "SPEC.md").read_text(encoding="utf-8")
    fmt = re.search(r'`"(<2sBBBBHIIQQQII5sB2x15f)"`', spec)
    assert fmt is not None
    assert struct.calcsize(fmt.group(1)) + TRAILER_SIZE == 124
    offsets = {
        "`session_id`": 8,
        "`seq`": 12,
        "`t_send_ns`": 16,
        "`t_glove_ns`": 24,
        "`t_mocap_ns`": 32,
        "`mocap_frame`": 40,
        "`glove_counter`": 44,
        "`pressure[thumb]`": 48,
        "`glove_missed`": 53,
        "`pos[thumb].x`": 56,
    }
    for field, offset in offsets.items():
        assert re.search(rf"^\| {offset}\s+\|[^\n]*\| {re.escape(field)}", spec, re.M), field
