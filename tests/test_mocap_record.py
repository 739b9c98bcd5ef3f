"""Mocap capture records (link type 148): round trips, hostile bytes, captures."""

from __future__ import annotations

import contextlib
import io
import math
from pathlib import Path

import msgpack
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hrc.capture import LINKTYPE_USER1, CaptureRecord, PcapngWriter, open_capture
from hrc.errors import DecodeError
from hrc.mocap.record import (
    MAX_RECORD_SIZE,
    decode_mocap_observation,
    decode_mocap_record,
    encode_mocap_record,
)
from hrc.mocap.sample import MarkerObservation, MocapSample
from hrc.wire.constants import MarkerState

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
samples = st.builds(
    MocapSample,
    t_ns=st.integers(0, 2**64 - 1),
    frame=st.integers(0, 2**32 - 1),
    positions=st.tuples(*[finite] * 15),
    states=st.tuples(*[st.sampled_from(MarkerState)] * 5),
)
coords = st.floats(-1e5, 1e5, allow_nan=False)


def _sample(**kw: object) -> MocapSample:
    base: dict[str, object] = {
        "t_ns": 123_456_789,
        "frame": 42,
        "positions": tuple(float(i) for i in range(15)),
        "states": (MarkerState.SEEN,) * 4 + (MarkerState.LOST,),
    }
    base.update(kw)
    return MocapSample(**base)  # type: ignore[arg-type]


def _body(**changes: object) -> bytes:
    body: dict[str, object] = msgpack.unpackb(encode_mocap_record(_sample()))
    for k, v in changes.items():
        if v is None:
            del body[k]
        else:
            body[k] = v
    return bytes(msgpack.packb(body))


@given(samples)
def test_round_trip(sample: MocapSample) -> None:
    assert decode_mocap_record(encode_mocap_record(sample)) == sample


@given(
    samples,
    st.lists(st.lists(coords, min_size=3, max_size=3), min_size=5, max_size=5),
    st.tuples(*[st.booleans()] * 5),
    st.none() | st.lists(st.lists(coords, min_size=3, max_size=3), min_size=4, max_size=4),
)
def test_round_trip_with_observation(
    sample: MocapSample,
    world: list[list[float]],
    visible: tuple[bool, ...],
    table: list[list[float]] | None,
) -> None:
    obs = MarkerObservation(sample.t_ns, sample.frame, np.array(world), visible, table)
    data = encode_mocap_record(sample, obs)
    assert len(data) <= MAX_RECORD_SIZE
    assert decode_mocap_record(data) == sample
    back = decode_mocap_observation(data)
    assert back is not None
    assert back.visible == visible
    seen = np.array(visible)
    np.testing.assert_array_equal(back.world[seen], np.array(world)[seen])
    assert not back.world[~seen].any()  # unseen markers are written as zeros
    if table is None:
        assert back.table_markers is None
    else:
        assert back.table_markers is not None
        np.testing.assert_array_equal(back.table_markers, np.array(table))


def test_observation_absent() -> None:
    assert decode_mocap_observation(encode_mocap_record(_sample())) is None


@given(st.binary(max_size=2048))
def test_arbitrary_bytes_only_raise_decode_error(data: bytes) -> None:
    with contextlib.suppress(DecodeError):
        decode_mocap_record(data)
    with contextlib.suppress(DecodeError):
        decode_mocap_observation(data)


scalars = st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1) | st.floats() | st.text()
values = st.recursive(
    scalars,
    lambda inner: st.lists(inner, max_size=20) | st.dictionaries(st.text(), inner),
    max_leaves=20,
)


@given(
    st.dictionaries(
        st.sampled_from(
            ["version", "frame", "t_ns", "positions", "states", "visible", "raw", "table", "x"]
        ),
        values,
    )
)
def test_arbitrary_maps_only_raise_decode_error(body: dict[str, object]) -> None:
    data = msgpack.packb(body)
    for decode in (decode_mocap_record, decode_mocap_observation):
        with contextlib.suppress(DecodeError):
            decode(data)


@pytest.mark.parametrize(
    ("changes", "reason"),
    [
        ({"version": None}, "missing_field"),
        ({"version": 2}, "bad_version"),
        ({"version": True}, "bad_version"),
        ({"frame": None}, "missing_field"),
        ({"frame": -1}, "bad_field"),
        ({"frame": 2**32}, "bad_field"),
        ({"frame": True}, "bad_field"),
        ({"t_ns": 1.5}, "bad_field"),
        ({"positions": [0.0] * 14}, "bad_field"),
        ({"positions": [0.0] * 14 + [math.nan]}, "bad_field"),
        ({"positions": [0.0] * 14 + [math.inf]}, "bad_field"),
        ({"positions": [0.0] * 14 + [True]}, "bad_field"),
        ({"positions": [0.0] * 14 + ["1"]}, "bad_field"),
        ({"states": [0, 0, 0, 0, 3]}, "bad_field"),
        ({"states": [0, 0, 0, 0, False]}, "bad_field"),
        ({"states": [0, 0, 0, 0]}, "bad_field"),
    ],
)
def test_rejections(changes: dict[str, object], reason: str) -> None:
    with pytest.raises(DecodeError) as e:
        decode_mocap_record(_body(**changes))
    assert e.value.reason == reason


def test_observation_rejections() -> None:
    with pytest.raises(DecodeError) as e:
        decode_mocap_observation(_body(raw=[0.0] * 15))
    assert e.value.reason == "missing_field"  # raw without visible
    with pytest.raises(DecodeError) as e:
        decode_mocap_observation(_body(raw=[0.0] * 15, visible=[1, 1, 1, 1, 1]))
    assert e.value.reason == "bad_field"  # visible must be bools


def test_framing_rejections() -> None:
    good = encode_mocap_record(_sample())
    for data, reason in [
        (b"", "bad_msgpack"),
        (good[:-1], "bad_msgpack"),
        (good + b"\x00", "bad_msgpack"),  # one map, nothing after it
        (msgpack.packb([1, 2]), "bad_msgpack"),
        (msgpack.packb({"version": 1, "x": "y" * 100}), "bad_msgpack"),  # str over the bound
        (b"\x90" * (MAX_RECORD_SIZE + 1), "oversized"),
        (msgpack.packb({"version": 1, "x": [[[[1]]]]}), "too_deep"),
    ]:
        with pytest.raises(DecodeError) as e:
            decode_mocap_record(data)
        assert e.value.reason == reason, data[:20]


def test_unknown_keys_and_other_encodings_accepted() -> None:
    body = msgpack.unpackb(encode_mocap_record(_sample()))
    body["later_field"] = {"a": [1, 2]}
    body["positions"] = list(range(15))  # integers are numbers too
    got = decode_mocap_record(msgpack.packb(body, use_single_float=True))
    assert got.positions == tuple(float(i) for i in range(15))
    assert got.frame == 42


def test_capture_round_trip() -> None:
    """Records written to a pcapng among other link types read back as samples."""
    samples_in = [_sample(frame=i, t_ns=1_000 + i) for i in range(5)]
    buf = io.BytesIO()
    with PcapngWriter(buf) as w:
        for s in samples_in:
            w.write(CaptureRecord(s.t_ns, LINKTYPE_USER1, encode_mocap_record(s)))
            w.write(CaptureRecord(s.t_ns, 147, b"\xff\x01\x02\x03\x04\x05"))
    buf.seek(0)
    with open_capture(buf) as reader:
        got = [decode_mocap_record(r.data) for r in reader if r.linktype == LINKTYPE_USER1]
    assert got == samples_in


def test_spec_example_bytes() -> None:
    """protocol/SPEC.md section 10 shows this record byte for byte."""
    spec = (Path(__file__).resolve().parents[1] / "protocol" / "SPEC.md").read_text("utf-8")
    block = spec.split("<!-- mocap-record-example", 1)[1].split("```", 2)[1]
    lost, seen, extra = MarkerState.LOST, MarkerState.SEEN, MarkerState.EXTRAPOLATED
    sample = MocapSample(
        1_000_000_000,
        7,
        (12.5, -40.0, 3.25, 30.0, 60.0, 0.0, 0.0, 0.0, 0.0, -1.5, 2.0, 1e3, 0.0, 0.0, 0.0),
        (seen, seen, lost, extra, lost),
    )
    assert encode_mocap_record(sample) == bytes.fromhex(block)
