"""xArm wire formats: control framing (whole, split, byte by byte, garbage),
replies, and report packets read back by the SDK's own report structures."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st
from xarm.x3.report import ReportDataStructure

from hrc.errors import DecodeError
from hrc.xarm import wire
from hrc.xarm.wire import ReportKind, ReportSplitter, ReportState, Request, RequestFramer

requests = st.builds(
    Request,
    trans_id=st.integers(0, 0xFFFF),
    protocol=st.sampled_from(sorted(wire.PROTOCOLS)),
    code=st.integers(0, 255),
    payload=st.binary(max_size=64),
)


def encode(r: Request) -> bytes:
    return wire.encode_request(r.trans_id, r.protocol, r.code, r.payload)


@given(st.lists(requests, max_size=8))
def test_framer_whole(reqs: list[Request]) -> None:
    f = RequestFramer()
    assert f.feed(b"".join(map(encode, reqs))) == reqs
    assert f.pending == 0
    assert not f.errors


@given(st.lists(requests, min_size=1, max_size=6), st.data())
def test_framer_split_anywhere(reqs: list[Request], data: st.DataObject) -> None:
    blob = b"".join(map(encode, reqs))
    cuts = sorted(data.draw(st.lists(st.integers(0, len(blob)), max_size=6)))
    f = RequestFramer()
    out: list[Request] = []
    prev = 0
    for c in [*cuts, len(blob)]:
        out += f.feed(blob[prev:c])
        prev = c
    assert out == reqs


@given(st.lists(requests, min_size=1, max_size=4))
def test_framer_byte_by_byte(reqs: list[Request]) -> None:
    f = RequestFramer()
    out: list[Request] = []
    for b in b"".join(map(encode, reqs)):
        out += f.feed(bytes([b]))
    assert out == reqs


@given(st.binary(max_size=600))
def test_framer_garbage_never_raises_and_stays_bounded(junk: bytes) -> None:
    f = RequestFramer()
    for r in f.feed(junk):
        assert r.protocol in wire.PROTOCOLS
    assert f.pending < wire.HEADER_LEN + wire.MAX_LENGTH


@given(
    st.integers(1, 40),
    requests.filter(lambda r: r.trans_id > 3 and r.trans_id & 0xFF != 0),
)
def test_framer_resyncs_after_garbage(n_junk: int, req: Request) -> None:
    # 0xFF junk is never a protocol id, and with such a transaction id no header
    # straddling junk and frame is valid either: the framer must skip the junk
    # byte by byte, count it, and find the real frame. (A header that straddles
    # and happens to be valid is indistinguishable from a real one.)
    f = RequestFramer()
    assert f.feed(b"\xff" * n_junk + encode(req)) == [req]
    assert sum(f.errors.values()) >= 1
    assert f.last_error is not None
    assert f.last_error.reason in {"bad_protocol", "bad_length"}


def test_framer_rejects_zero_and_huge_lengths() -> None:
    f = RequestFramer()
    assert f.feed(struct.pack(">HHH", 1, 2, 0)) == []
    assert f.errors["bad_length"] >= 1
    f2 = RequestFramer()
    f2.feed(struct.pack(">HHH", 1, 2, wire.MAX_LENGTH + 1) + bytes(10))
    assert f2.errors["bad_length"] >= 1


def test_framer_clear_drops_a_partial_frame() -> None:
    f = RequestFramer()
    blob = wire.encode_request(7, 2, 13)
    f.feed(blob[:4])
    assert f.pending == 4
    f.clear()
    assert f.feed(blob) == [Request(7, 2, 13, b"")]


@given(requests.filter(lambda r: r.protocol != 0), st.integers(0, 255), st.binary(max_size=80))
def test_reply_roundtrip_and_sdk_length_rule(req: Request, status: int, payload: bytes) -> None:
    data = wire.encode_reply(req, status, payload)
    assert wire.decode_reply(data) == (req.trans_id, req.protocol, req.code, status, payload)
    # The SDK reads length - 2 payload bytes after the status byte at offset 8.
    assert struct.unpack_from(">H", data, 4)[0] - 2 == len(payload)


def test_decode_reply_rejects_bad_input() -> None:
    with pytest.raises(DecodeError) as e:
        wire.decode_reply(b"\x00\x01")
    assert e.value.reason == "short"
    good = wire.encode_reply(Request(1, 2, 13, b""), 0, b"\x02")
    with pytest.raises(DecodeError) as e2:
        wire.decode_reply(good + b"\x00")
    assert e2.value.reason == "bad_length"


def test_modbus_exception_is_what_the_sdk_checks() -> None:
    # SDK standard path: recv_data[7] == pdu[0] + 0x80, exception code at [8].
    req = Request(5, 0, 1, bytes([0x03, 0, 0, 0, 1]))
    data = wire.encode_modbus_exception(req, 0x01)
    assert data[7] == 0x83
    assert data[8] == 0x01
    assert struct.unpack_from(">H", data, 4)[0] + 6 == len(data)


def test_f32_values_checks_length() -> None:
    assert wire.f32_values(wire.pack_f32([1.5, -2.0])) == (1.5, -2.0)
    with pytest.raises(DecodeError):
        wire.f32_values(b"\x00" * 7, 0, 2)


f32 = st.floats(-1e6, 1e6, width=32)


@st.composite
def report_states(draw: st.DrawFn) -> ReportState:
    def vec(n: int) -> tuple[float, ...]:
        return tuple(draw(st.lists(f32, min_size=n, max_size=n)))

    return ReportState(
        state=draw(st.integers(0, 9)),
        mode=draw(st.integers(0, 11)),
        cmd_num=draw(st.integers(0, 0xFFFF)),
        angles=vec(7),
        pose=vec(6),
        torque=vec(7),
        mtbrake=draw(st.integers(0, 255)),
        mtable=draw(st.integers(0, 255)),
        error_code=draw(st.integers(0, 255)),
        warn_code=draw(st.integers(0, 255)),
        collis_sens=draw(st.integers(0, 5)),
        teach_sens=draw(st.integers(0, 5)),
        joint_speeds=vec(7),
        tcp_speed=draw(f32),
        count=draw(st.integers(0, 2**32 - 1)),
        temperatures=tuple(draw(st.lists(st.integers(-128, 127), min_size=7, max_size=7))),
    )


@given(report_states(), st.sampled_from(list(ReportKind)))
def test_report_roundtrip_constant_length(s: ReportState, kind: ReportKind) -> None:
    data = wire.encode_report(kind, s)
    assert len(data) == kind.length == struct.unpack_from(">I", data)[0]
    back = wire.decode_report(kind, data)
    assert (back.state, back.mode, back.cmd_num, back.angles) == (
        s.state,
        s.mode,
        s.cmd_num,
        s.angles,
    )
    if kind is not ReportKind.REAL:
        assert (back.error_code, back.warn_code, back.mtable) == (
            s.error_code,
            s.warn_code,
            s.mtable,
        )
    # Every field survives: encoding what was decoded gives the same bytes.
    assert wire.encode_report(kind, back) == data


def test_rich_report_layout_as_the_sdk_reads_it() -> None:
    s = ReportState(
        state=2,
        mode=1,
        angles=(0.5, -0.25, 0.125, 0, 0, 0, 0),
        error_code=24,
        warn_code=7,
        mtbrake=0x3F,
        mtable=0x3F,
    )
    data = wire.encode_report(ReportKind.RICH, s)
    assert len(data) >= 245  # the SDK's minimum for a rich report
    assert data[4] >> 4 == 1  # mode in the high nibble
    assert data[4] & 0x0F == 2  # state in the low nibble
    sdk = ReportDataStructure.create(30002, is_radian=True)
    sdk.update(data)
    assert sdk.data_size == len(data)
    assert sdk.error_code == 24
    assert sdk.warn_code == 7
    assert sdk.actual_joint_angle[:3] == pytest.approx([0.5, -0.25, 0.125])
    assert sdk.joint_max_speed == pytest.approx(math.pi, rel=1e-6)


def test_real_report_as_the_sdk_reads_it() -> None:
    data = wire.encode_report(ReportKind.REAL, ReportState(state=1, mode=1, angles=(0.1,) * 7))
    sdk = ReportDataStructure.create(30003, is_radian=True)
    sdk.update(data)
    assert sdk.data_size == 87
    assert sdk.actual_joint_angle == pytest.approx([0.1] * 7, rel=1e-6)


def test_report_rejects_bad_fields_and_packets() -> None:
    with pytest.raises(ValueError, match="angles"):
        wire.encode_report(ReportKind.RICH, ReportState(angles=(0.0,) * 6))
    with pytest.raises(ValueError, match="4-bit"):
        wire.encode_report(ReportKind.RICH, ReportState(mode=16))
    with pytest.raises(DecodeError):
        wire.decode_report(ReportKind.RICH, bytes(100))
    data = bytearray(wire.encode_report(ReportKind.NORMAL, ReportState()))
    data[3] ^= 1
    with pytest.raises(DecodeError) as e:
        wire.decode_report(ReportKind.NORMAL, bytes(data))
    assert e.value.reason == "bad_length"


@given(st.lists(report_states(), min_size=1, max_size=4), st.data())
def test_report_splitter_whole_split_bytewise(
    states: list[ReportState], data: st.DataObject
) -> None:
    blob = b"".join(wire.encode_report(ReportKind.RICH, s) for s in states)
    whole = ReportSplitter().feed(blob)
    assert len(whole) == len(states)
    step = data.draw(st.integers(1, 97))
    sp = ReportSplitter()
    parts: list[bytes] = []
    for i in range(0, len(blob), step):
        parts += sp.feed(blob[i : i + step])
    assert parts == whole
    assert not sp.errors


def test_report_splitter_counts_a_changed_length() -> None:
    sp = ReportSplitter()
    a = wire.encode_report(ReportKind.RICH, ReportState())
    b = wire.encode_report(ReportKind.NORMAL, ReportState())
    out = sp.feed(a + b + bytes(len(a) - len(b)) + a)
    assert sp.errors["length_changed"] == 1
    assert out[0] == a
    assert out[-1] == a


@given(st.binary(max_size=400))
def test_report_splitter_garbage(junk: bytes) -> None:
    sp = ReportSplitter()
    for pkt in sp.feed(junk):
        assert len(pkt) == sp.size
