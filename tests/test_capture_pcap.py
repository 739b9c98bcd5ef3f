"""Classic pcap: round trips, known bytes, both byte orders, truncation, fuzzing, samples."""

from __future__ import annotations

import io
import os
import struct
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hrc.capture import (
    LINKTYPE_RAW,
    LINKTYPE_USER0,
    CaptureFormat,
    CaptureRecord,
    PcapReader,
    PcapWriter,
    RawChunk,
    iter_raw_chunks,
    open_capture,
    read_raw_dump,
    sniff_format,
)
from hrc.capture.pcap import MAGIC_NSEC, MAGIC_USEC
from hrc.errors import CaptureError

# The first record of glove-clean.pcap, as bytes: µs magic, little-endian, snaplen 65535,
# link type 147, then t = 1700000060.058245 s and 8 bytes of serial data.
KNOWN_USEC = bytes.fromhex(
    "d4c3b2a1 0200 0400 00000000 00000000 ffff0000 93000000"
    "3cf15365 85e30000 08000000 08000000 1232ff1137311232"
)
KNOWN_T_NS = 1_700_000_060_058_245_000
KNOWN_DATA = bytes.fromhex("1232ff1137311232")


def write_pcap(
    records: list[CaptureRecord], *, nanosecond: bool = True, snaplen: int = 262144
) -> bytes:
    buf = io.BytesIO()
    with PcapWriter(buf, LINKTYPE_USER0, nanosecond=nanosecond, snaplen=snaplen) as w:
        for r in records:
            w.write(r)
    return buf.getvalue()


def read_all(data: bytes, *, strict: bool = True) -> list[CaptureRecord]:
    return list(PcapReader(io.BytesIO(data), strict=strict))


def read_until_error(data: bytes) -> tuple[list[CaptureRecord], CaptureError | None]:
    """Everything the reader yields, and the error it ends with, if any."""
    out: list[CaptureRecord] = []
    try:
        for r in open_capture(io.BytesIO(data)):
            out.append(r)  # noqa: PERF402 - a loop keeps what came before the error
    except CaptureError as e:
        return out, e
    return out, None


def rec(t_ns: int, data: bytes, orig_len: int | None = None) -> CaptureRecord:
    return CaptureRecord(t_ns, LINKTYPE_USER0, data, orig_len)


# --- round trips -------------------------------------------------------------------------


def test_round_trip_ns_is_exact(tmp_path: Path) -> None:
    records = [
        rec(1_700_000_000_123_456_789, b"\x12\x32\xff"),
        rec(1_700_000_000_123_456_790, b""),
        rec(0, b"\x00" * 300),
        rec(2**32 * 10**9 - 1, b"end"),
    ]
    path = tmp_path / "glove.pcap"
    with PcapWriter(path, LINKTYPE_USER0) as w:
        for r in records:
            w.write(r)
    with PcapReader(path) as reader:
        assert reader.nanosecond
        assert reader.byte_order == "little"
        assert reader.linktype == LINKTYPE_USER0
        assert reader.version == (2, 4)
        assert list(reader) == records
    assert path.read_bytes()[:4] == struct.pack("<I", MAGIC_NSEC)


def test_pairs_get_the_file_linktype() -> None:
    buf = io.BytesIO()
    with PcapWriter(buf, LINKTYPE_RAW) as w:
        w.write((5, b"ip"))
    assert read_all(buf.getvalue()) == [CaptureRecord(5, LINKTYPE_RAW, b"ip")]


def test_microsecond_writer_floors_to_the_microsecond() -> None:
    data = write_pcap([rec(1_999_999_999, b"a"), rec(3_000_000_500, b"b")], nanosecond=False)
    assert data[:4] == struct.pack("<I", MAGIC_USEC)
    reader = PcapReader(io.BytesIO(data))
    assert not reader.nanosecond
    assert [r.t_ns for r in reader] == [1_999_999_000, 3_000_000_000]


def test_microsecond_known_bytes_read() -> None:
    reader = PcapReader(io.BytesIO(KNOWN_USEC))
    assert (reader.linktype, reader.snaplen, reader.nanosecond) == (147, 65535, False)
    assert list(reader) == [rec(KNOWN_T_NS, KNOWN_DATA)]


def test_microsecond_known_bytes_written() -> None:
    assert write_pcap([rec(KNOWN_T_NS, KNOWN_DATA)], nanosecond=False, snaplen=65535) == KNOWN_USEC


def test_snaplen_cuts_data_and_keeps_orig_len() -> None:
    out = read_all(write_pcap([rec(1, b"abcdef")], snaplen=4))
    assert out == [rec(1, b"abcd", orig_len=6)]
    assert out[0].wire_len == 6


def test_orig_len_round_trips() -> None:
    assert read_all(write_pcap([rec(1, b"ab", orig_len=1500)])) == [rec(1, b"ab", 1500)]


def test_writer_rejects_bad_input() -> None:
    w = PcapWriter(io.BytesIO(), LINKTYPE_USER0)
    with pytest.raises(TypeError, match="int nanoseconds"):
        w.write((1.5, b"x"))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="range"):
        w.write(rec(-1, b"x"))
    with pytest.raises(ValueError, match="range"):
        w.write(rec(2**32 * 10**9, b"x"))
    with pytest.raises(ValueError, match="one link type"):
        w.write(CaptureRecord(0, LINKTYPE_RAW, b"x"))
    with pytest.raises(ValueError, match="orig_len"):
        w.write(rec(0, b"xyz", orig_len=2))
    w.close()
    with pytest.raises(ValueError, match="closed"):
        w.write(rec(0, b"x"))
    with pytest.raises(ValueError, match="snaplen"):
        PcapWriter(io.BytesIO(), LINKTYPE_USER0, snaplen=0)


def test_writer_leaves_a_callers_stream_open() -> None:
    buf = io.BytesIO()
    PcapWriter(buf, LINKTYPE_USER0).close()
    assert not buf.closed
    assert len(buf.getvalue()) == 24
    assert read_all(buf.getvalue()) == []


def test_reader_closes_a_file_it_opened(tmp_path: Path) -> None:
    path = tmp_path / "g.pcap"
    with PcapWriter(path, LINKTYPE_USER0) as w:
        w.write((1, b"a"))
        w.write((2, b"b"))
    reader = open_capture(path)
    assert next(reader) == rec(1, b"a")
    reader.close()
    assert list(reader) == []
    with open_capture(path) as reader:
        pass
    assert list(reader) == []
    assert len(list(open_capture(str(path)))) == 2


def test_record_rejects_float_time() -> None:
    with pytest.raises(TypeError):
        CaptureRecord(1.0, LINKTYPE_USER0, b"")  # type: ignore[arg-type]
    assert rec(1_500_000_000, b"").t == 1.5


# --- both byte orders, built by hand -----------------------------------------------------


@pytest.mark.parametrize(
    ("order", "magic", "scale"),
    [("<", MAGIC_USEC, 1000), (">", MAGIC_USEC, 1000), ("<", MAGIC_NSEC, 1), (">", MAGIC_NSEC, 1)],
)
def test_hand_built_files_in_each_byte_order(order: str, magic: int, scale: int) -> None:
    data = struct.pack(order + "IHHiIII", magic, 2, 4, 0, 0, 65535, LINKTYPE_USER0)
    data += struct.pack(order + "IIII", 1_700_000_000, 999_999, 3, 3) + b"\x01\x02\x03"
    data += struct.pack(order + "IIII", 1_700_000_001, 1, 0, 0)
    reader = PcapReader(io.BytesIO(data))
    assert reader.byte_order == ("big" if order == ">" else "little")
    assert reader.nanosecond == (scale == 1)
    assert reader.linktype == LINKTYPE_USER0
    assert list(reader) == [
        rec(1_700_000_000 * 10**9 + 999_999 * scale, b"\x01\x02\x03"),
        rec(1_700_000_001 * 10**9 + 1 * scale, b""),
    ]
    assert len(list(open_capture(io.BytesIO(data)))) == 2


def test_fcs_bits_are_not_part_of_the_linktype() -> None:
    data = struct.pack("<IHHiIII", MAGIC_USEC, 2, 4, 0, 0, 65535, 0x1000_0000 | LINKTYPE_USER0)
    assert PcapReader(io.BytesIO(data)).linktype == LINKTYPE_USER0


# --- defects -----------------------------------------------------------------------------


def header(snaplen: int = 65535, major: int = 2) -> bytes:
    return struct.pack("<IHHiIII", MAGIC_NSEC, major, 4, 0, 0, snaplen, LINKTYPE_USER0)


@pytest.mark.parametrize(
    ("data", "reason"),
    [
        (b"", "truncated_header"),
        (header()[:10], "truncated_header"),
        (b"\x0a\x0d\x0d\x0a" + b"\0" * 20, "bad_magic"),
        (b"GLOV" + b"\0" * 20, "bad_magic"),
        (header(major=1), "bad_version"),
    ],
)
def test_bad_headers(data: bytes, reason: str) -> None:
    with pytest.raises(CaptureError) as info:
        PcapReader(io.BytesIO(data))
    assert info.value.reason == reason


@pytest.mark.parametrize(
    ("snaplen", "caplen"), [(100, 101), (0, 256 * 1024 * 1024 + 1), (2**32 - 1, 2**32 - 1)]
)
def test_absurd_caplen_after_the_good_records(snaplen: int, caplen: int) -> None:
    good = struct.pack("<IIII", 1, 2, 1, 1) + b"x"
    data = header(snaplen) + good + struct.pack("<IIII", 1, 3, caplen, caplen) + b"yy"
    out, err = read_until_error(data)
    assert out == [rec(1_000_000_002, b"x")]
    assert err is not None
    assert err.reason == "bad_caplen"
    # strict=False only forgives a truncated tail, not corruption.
    with pytest.raises(CaptureError, match="bad_caplen"):
        read_all(data, strict=False)


def test_open_capture_names_raw_dumps() -> None:
    with pytest.raises(CaptureError, match="iter_raw_chunks") as info:
        open_capture(io.BytesIO(b"\x12\x32\xff\x11\x37\x31"))
    assert info.value.reason == "unknown_format"


def test_sniff_format() -> None:
    assert sniff_format(KNOWN_USEC) is CaptureFormat.PCAP
    assert sniff_format(struct.pack(">I", MAGIC_NSEC)) is CaptureFormat.PCAP
    assert sniff_format(b"\x0a\x0d\x0d\x0a") is CaptureFormat.PCAPNG
    assert sniff_format(b"\xd4\xc3") is None


def test_raw_dumps_are_read_in_chunks(tmp_path: Path) -> None:
    path = tmp_path / "serial.bin"
    path.write_bytes(bytes(range(10)))
    assert list(iter_raw_chunks(path, 4)) == [b"\0\1\2\3", b"\4\5\6\7", b"\x08\x09"]
    assert list(read_raw_dump(path)) == [RawChunk(None, bytes(range(10)))]
    with pytest.raises(ValueError, match="chunk_size"):
        next(iter_raw_chunks(path, 0))


def small_file() -> tuple[bytes, list[CaptureRecord], list[int]]:
    """A 3-record file, its records, and the offset where each record ends."""
    records = [rec(10, b"abcde"), rec(20, b""), rec(30, b"xyz")]
    data = write_pcap(records)
    ends = [24 + 21, 24 + 21 + 16, 24 + 21 + 16 + 19]
    assert len(data) == ends[-1]
    return data, records, ends


def test_truncation_at_every_offset_loses_nothing_readable() -> None:
    data, records, ends = small_file()
    for cut in range(len(data) + 1):
        part = data[:cut]
        complete = [r for r, end in zip(records, ends, strict=True) if end <= cut]
        if cut < 24:
            with pytest.raises(CaptureError) as info:
                open_capture(io.BytesIO(part))
            assert info.value.reason == "truncated_header", cut
            continue
        out, err = read_until_error(part)
        assert out == complete, cut
        at_boundary = cut == 24 or cut in ends
        if at_boundary:
            assert err is None, cut
        else:
            assert err is not None, cut
            assert err.reason == "truncated_record", cut
            assert "offset" in err.detail
        lenient = PcapReader(io.BytesIO(part), strict=False)
        assert list(lenient) == complete, cut
        assert lenient.truncated == (not at_boundary), cut


# --- properties --------------------------------------------------------------------------

_datas = st.binary(max_size=64)


@st.composite
def pcap_records(draw: st.DrawFn, ns: bool) -> CaptureRecord:
    t = draw(st.integers(0, 2**32 * 10**9 - 1))
    if not ns:
        t -= t % 1000
    data = draw(_datas)
    orig = draw(st.none() | st.integers(len(data) + 1, 2**32 - 1))
    return rec(t, data, orig)


@settings(deadline=None)
@given(st.lists(pcap_records(ns=True), max_size=20))
def test_property_ns_round_trip(records: list[CaptureRecord]) -> None:
    assert read_all(write_pcap(records)) == records


@settings(deadline=None)
@given(st.lists(pcap_records(ns=False), max_size=20))
def test_property_usec_round_trip(records: list[CaptureRecord]) -> None:
    assert read_all(write_pcap(records, nanosecond=False)) == records


@settings(deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=200))
def test_property_arbitrary_bytes_raise_only_capture_error(data: bytes) -> None:
    read_until_error(data)
    read_until_error(struct.pack("<I", MAGIC_NSEC) + data)
    read_until_error(struct.pack(">I", MAGIC_USEC) + data)


@settings(deadline=None)
@given(st.data())
def test_property_mutated_files_raise_only_capture_error(draw: st.DataObject) -> None:
    data = bytearray(small_file()[0])
    for _ in range(draw.draw(st.integers(1, 4))):
        pos = draw.draw(st.integers(0, len(data) - 1))
        data[pos] = draw.draw(st.integers(0, 255))
    cut = draw.draw(st.integers(0, len(data)))
    read_until_error(bytes(data[:cut]))


# --- real samples ------------------------------------------------------------------------


def samples_dir() -> Path | None:
    env = os.environ.get("HRC_SHARED")
    candidates = [Path(env) / "samples"] if env else []
    candidates.append(Path(__file__).resolve().parents[2] / "shared" / "samples")
    return next((p for p in candidates if p.is_dir()), None)


@pytest.mark.parametrize("name", ["glove-clean.pcap", "glove-faults.pcap"])
def test_real_glove_samples(name: str) -> None:
    samples = samples_dir()
    if samples is None:
        pytest.skip("no shared/samples next to the repo (set HRC_SHARED to the shared folder)")
    with open_capture(samples / name) as reader:
        records = list(reader)
        assert isinstance(reader, PcapReader)
        assert (reader.linktype, reader.nanosecond) == (LINKTYPE_USER0, False)
    assert len(records) > 900
    assert sum(len(r.data) for r in records) > 7000
    assert all(r.linktype == LINKTYPE_USER0 for r in records)
