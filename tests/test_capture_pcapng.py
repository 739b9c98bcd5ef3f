"""pcapng: round trips, hand-built sections in both byte orders, block types, truncation."""

from __future__ import annotations

import io
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hrc.capture import (
    LINKTYPE_RAW,
    LINKTYPE_USER0,
    LINKTYPE_USER1,
    CaptureRecord,
    Interface,
    PcapngReader,
    PcapngWriter,
    open_capture,
)
from hrc.capture.pcapng import BT_EPB, BT_IDB, BT_PB, BT_SHB, BT_SPB, BYTE_ORDER_MAGIC
from hrc.errors import CaptureError


def write_ng(
    records: list[CaptureRecord], linktypes: tuple[int, ...] = (), *, nanosecond: bool = True
) -> bytes:
    buf = io.BytesIO()
    with PcapngWriter(buf, linktypes, nanosecond=nanosecond) as w:
        for r in records:
            w.write(r)
    return buf.getvalue()


def read_all(data: bytes, *, strict: bool = True) -> list[CaptureRecord]:
    return list(PcapngReader(io.BytesIO(data), strict=strict))


def read_until_error(data: bytes) -> tuple[list[CaptureRecord], CaptureError | None]:
    out: list[CaptureRecord] = []
    try:
        for r in open_capture(io.BytesIO(data)):
            out.append(r)  # noqa: PERF402 - a loop keeps what came before the error
    except CaptureError as e:
        return out, e
    return out, None


# --- hand-built blocks, either byte order ------------------------------------------------


def pad(b: bytes) -> bytes:
    return b + b"\0" * (-len(b) % 4)


def block(o: str, btype: int, body: bytes) -> bytes:
    body = pad(body)
    total = 12 + len(body)
    return struct.pack(o + "II", btype, total) + body + struct.pack(o + "I", total)


def opt(o: str, code: int, value: bytes) -> bytes:
    return struct.pack(o + "HH", code, len(value)) + pad(value)


def shb(o: str) -> bytes:
    return block(o, BT_SHB, struct.pack(o + "IHHq", BYTE_ORDER_MAGIC, 1, 0, -1))


def idb(o: str, linktype: int, options: bytes = b"", snaplen: int = 0) -> bytes:
    return block(o, BT_IDB, struct.pack(o + "HHI", linktype, 0, snaplen) + options)


def epb(o: str, if_id: int, ts: int, data: bytes, orig_len: int | None = None) -> bytes:
    head = struct.pack(
        o + "IIIII", if_id, ts >> 32, ts & 0xFFFFFFFF, len(data), orig_len or len(data)
    )
    return block(o, BT_EPB, head + data)


# --- round trips -------------------------------------------------------------------------


def test_mixed_linktypes_round_trip_with_one_interface_each() -> None:
    records = [
        CaptureRecord(1_700_000_000_000_000_001, LINKTYPE_USER0, b"\x12\x32"),
        CaptureRecord(1_700_000_000_000_000_002, LINKTYPE_USER1, b"\x81\xa1t\x01"),
        CaptureRecord(1_700_000_000_000_000_003, LINKTYPE_RAW, b"E\0\0\x1c" + b"\0" * 24),
        CaptureRecord(1_700_000_000_000_000_004, LINKTYPE_USER0, b"\xff", orig_len=9),
    ]
    buf = io.BytesIO()
    with PcapngWriter(buf) as w:
        for r in records:
            w.write(r)
        assert w.linktypes == [LINKTYPE_USER0, LINKTYPE_USER1, LINKTYPE_RAW]
    reader = PcapngReader(io.BytesIO(buf.getvalue()))
    assert list(reader) == records
    assert reader.linktypes == [LINKTYPE_USER0, LINKTYPE_USER1, LINKTYPE_RAW]
    assert {i.ts_resol for i in reader.interfaces} == {9}


def test_declared_linktypes_and_pairs() -> None:
    data = write_ng([], (LINKTYPE_USER1, LINKTYPE_USER0))
    reader = PcapngReader(io.BytesIO(data))
    assert list(reader) == []
    assert reader.linktypes == [LINKTYPE_USER1, LINKTYPE_USER0]

    buf = io.BytesIO()
    with PcapngWriter(buf, [LINKTYPE_USER0]) as w:
        w.write((7, b"ab"))
    assert read_all(buf.getvalue()) == [CaptureRecord(7, LINKTYPE_USER0, b"ab")]
    with pytest.raises(ValueError, match="declared"):
        PcapngWriter(io.BytesIO()).write((7, b"ab"))


def test_writer_bytes_are_as_specified() -> None:
    data = write_ng([CaptureRecord(2**32 + 5, LINKTYPE_USER0, b"abcde")])
    # The writer ends each option list with an explicit opt_endofopt.
    expected = block("<", BT_SHB, struct.pack("<IHHq", BYTE_ORDER_MAGIC, 1, 0, -1) + b"\0" * 4)
    expected += idb("<", LINKTYPE_USER0, opt("<", 9, b"\x09") + b"\0" * 4, snaplen=262144)
    expected += epb("<", 0, 2**32 + 5, b"abcde")
    assert data == expected


def test_microsecond_writer() -> None:
    data = write_ng([CaptureRecord(1_234_567_891, LINKTYPE_USER0, b"")], nanosecond=False)
    reader = PcapngReader(io.BytesIO(data))
    assert [r.t_ns for r in reader] == [1_234_567_000]
    assert reader.interfaces[0].ts_resol == 6


def test_writer_rejects_bad_input() -> None:
    w = PcapngWriter(io.BytesIO())
    with pytest.raises(ValueError, match="16-bit"):
        w.write(CaptureRecord(0, 0x10000, b""))
    with pytest.raises(ValueError, match="range"):
        w.write(CaptureRecord(-1, LINKTYPE_USER0, b""))
    with pytest.raises(ValueError, match="range"):
        w.write(CaptureRecord(2**64, LINKTYPE_USER0, b""))


# --- reader features ---------------------------------------------------------------------


@pytest.mark.parametrize("o", ["<", ">"])
def test_hand_built_section_in_each_byte_order(o: str) -> None:
    data = (
        shb(o)
        + idb(o, LINKTYPE_USER0)  # no if_tsresol: µs
        + idb(o, LINKTYPE_USER1, opt(o, 9, b"\x09") + opt(o, 0, b""))
        + block(o, 0x0000_0005, b"\0" * 20)  # interface statistics: skipped
        + block(o, 0x0BAD_F00D, b"custom")  # unknown: skipped
        + epb(o, 0, 1_700_000_000_000_001, b"glove")
        + epb(o, 1, 1_700_000_000_000_000_002, b"mocap", orig_len=50)
    )
    reader = PcapngReader(io.BytesIO(data))
    assert list(reader) == [
        CaptureRecord(1_700_000_000_000_001_000, LINKTYPE_USER0, b"glove"),
        CaptureRecord(1_700_000_000_000_000_002, LINKTYPE_USER1, b"mocap", 50),
    ]
    assert reader.byte_order == ("big" if o == ">" else "little")


@pytest.mark.parametrize(
    ("resol", "ts", "t_ns"),
    [
        (b"\x06", 3, 3000),
        (b"\x03", 3, 3_000_000),
        (b"\x0c", 3_999, 3),  # picoseconds floor to ns
        (b"\x94", 1 << 20, 1_000_000_000),  # 2**-20 s units
        (b"\x81", 3, 1_500_000_000),
    ],
)
def test_if_tsresol(resol: bytes, ts: int, t_ns: int) -> None:
    data = shb("<") + idb("<", LINKTYPE_USER0, opt("<", 9, resol)) + epb("<", 0, ts, b"")
    assert [r.t_ns for r in read_all(data)] == [t_ns]


def test_if_tsoffset_adds_seconds() -> None:
    options = opt("<", 9, b"\x09") + opt("<", 14, struct.pack("<q", 100))
    data = shb("<") + idb("<", LINKTYPE_USER0, options) + epb("<", 0, 5, b"")
    assert Interface(LINKTYPE_USER0, 0, 9, 100).to_ns(5) == 100_000_000_005
    assert [r.t_ns for r in read_all(data)] == [100_000_000_005]


def test_simple_and_obsolete_packet_blocks() -> None:
    o = "<"
    spb = block(o, BT_SPB, struct.pack(o + "I", 10) + b"0123456789")
    pb = block(o, BT_PB, struct.pack(o + "HHIIII", 0, 0, 0, 42, 2, 2) + b"pb")
    data = (
        shb(o)
        + idb(o, LINKTYPE_USER0, snaplen=4)
        + block(o, BT_SPB, struct.pack(o + "I", 1) + b"s")  # before any timestamp: t = 0
        + pb
        + spb
    )
    assert read_all(data) == [
        CaptureRecord(0, LINKTYPE_USER0, b"s"),
        CaptureRecord(42_000, LINKTYPE_USER0, b"pb"),
        # snaplen 4 on the interface: the SPB's data is cut there
        CaptureRecord(42_000, LINKTYPE_USER0, b"0123", orig_len=10),
    ]


def test_new_section_resets_interfaces_and_byte_order() -> None:
    data = (
        shb("<")
        + idb("<", LINKTYPE_USER0)
        + epb("<", 0, 1, b"a")
        + shb(">")
        + idb(">", LINKTYPE_RAW, opt(">", 9, b"\x09"))
        + epb(">", 0, 2, b"b")
    )
    reader = PcapngReader(io.BytesIO(data))
    assert list(reader) == [
        CaptureRecord(1000, LINKTYPE_USER0, b"a"),
        CaptureRecord(2, LINKTYPE_RAW, b"b"),
    ]
    assert reader.byte_order == "big"
    assert reader.linktypes == [LINKTYPE_RAW]


# --- defects -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("data", "reason"),
    [
        (b"\x0a\x0d", "truncated_header"),
        (shb("<")[:20], "truncated_header"),
        (b"\x0a\x0d\x0d\x0a\x1c\0\0\0XXXX" + b"\0" * 16, "bad_magic"),
        (block("<", BT_SHB, struct.pack("<IHHq", BYTE_ORDER_MAGIC, 2, 0, -1)), "bad_version"),
        (block("<", BT_SHB, struct.pack("<IHH", BYTE_ORDER_MAGIC, 1, 0)), "bad_block"),
        (b"\x0a\x0d\x0d\x0a\x0d\0\0\0" + struct.pack("<I", BYTE_ORDER_MAGIC), "bad_block_length"),
    ],
)
def test_bad_section_headers(data: bytes, reason: str) -> None:
    with pytest.raises(CaptureError) as info:
        open_capture(io.BytesIO(data))
    assert info.value.reason == reason


GOOD = shb("<") + idb("<", LINKTYPE_USER0) + epb("<", 0, 1, b"ok")
GOOD_RECORD = CaptureRecord(1000, LINKTYPE_USER0, b"ok")


@pytest.mark.parametrize(
    ("tail", "reason"),
    [
        (epb("<", 3, 1, b"x"), "unknown_interface"),
        (struct.pack("<II", BT_EPB, 11) + b"\0" * 3, "bad_block_length"),
        (struct.pack("<II", BT_EPB, 2**31) + b"\0" * 16, "bad_block_length"),
        (struct.pack("<II", BT_EPB, 12) + struct.pack("<I", 16), "bad_block_length"),
        (block("<", BT_EPB, struct.pack("<IIIII", 0, 0, 0, 99, 99) + b"x"), "bad_caplen"),
        (block("<", BT_EPB, b"\0" * 8), "bad_block"),
        (idb("<", 1, struct.pack("<HH", 9, 40)), "bad_option"),
    ],
)
def test_defects_after_good_records(tail: bytes, reason: str) -> None:
    out, err = read_until_error(GOOD + tail)
    assert out == [GOOD_RECORD]
    assert err is not None
    assert err.reason == reason


def small_file() -> tuple[bytes, list[CaptureRecord], list[int], int]:
    """A file, its records, where each record's block ends, and where the SHB ends."""
    records = [
        CaptureRecord(10, LINKTYPE_USER0, b"abcde"),
        CaptureRecord(20, LINKTYPE_USER1, b""),
        CaptureRecord(30, LINKTYPE_USER0, b"xyz"),
    ]
    data = write_ng(records)
    shb_end = 32
    idb_len = 32
    e1 = shb_end + idb_len + 32 + 8  # EPB: 32 bytes of framing and fields + padded data
    e2 = e1 + idb_len + 32
    e3 = e2 + 32 + 4
    assert len(data) == e3
    return data, records, [e1, e2, e3], shb_end


def test_truncation_at_every_offset_loses_nothing_readable() -> None:
    data, records, ends, shb_end = small_file()
    idb_ends = {shb_end + 32, ends[0] + 32}
    for cut in range(len(data) + 1):
        part = data[:cut]
        complete = [r for r, end in zip(records, ends, strict=True) if end <= cut]
        if cut < shb_end:
            with pytest.raises(CaptureError) as info:
                open_capture(io.BytesIO(part))
            assert info.value.reason == "truncated_header", cut
            continue
        at_boundary = cut == shb_end or cut in ends or cut in idb_ends
        out, err = read_until_error(part)
        assert out == complete, cut
        if at_boundary:
            assert err is None, cut
        else:
            assert err is not None, cut
            assert err.reason == "truncated_block", cut
        lenient = PcapngReader(io.BytesIO(part), strict=False)
        assert list(lenient) == complete, cut
        assert lenient.truncated == (not at_boundary), cut


# --- properties --------------------------------------------------------------------------


@st.composite
def ng_records(draw: st.DrawFn) -> CaptureRecord:
    data = draw(st.binary(max_size=64))
    return CaptureRecord(
        draw(st.integers(0, 2**64 - 1)),
        draw(st.sampled_from([LINKTYPE_RAW, LINKTYPE_USER0, LINKTYPE_USER1, 0, 0xFFFF])),
        data,
        draw(st.none() | st.integers(len(data) + 1, 2**32 - 1)),
    )


@settings(deadline=None)
@given(st.lists(ng_records(), max_size=20))
def test_property_round_trip(records: list[CaptureRecord]) -> None:
    assert read_all(write_ng(records)) == records


@settings(deadline=None)
@given(st.binary(max_size=200))
def test_property_arbitrary_bytes_raise_only_capture_error(data: bytes) -> None:
    read_until_error(data)
    read_until_error(shb("<") + data)
    read_until_error(shb(">") + idb(">", 1) + data)


@settings(deadline=None)
@given(st.data())
def test_property_mutated_files_raise_only_capture_error(draw: st.DataObject) -> None:
    data = bytearray(small_file()[0])
    for _ in range(draw.draw(st.integers(1, 4))):
        pos = draw.draw(st.integers(0, len(data) - 1))
        data[pos] = draw.draw(st.integers(0, 255))
    cut = draw.draw(st.integers(0, len(data)))
    read_until_error(bytes(data[:cut]))
