"""A capture cut short (a full disk, a killed recorder): with ``warn=`` the readers
return every complete record and report the cut once, instead of raising; corruption
still raises. Cut at every byte offset of the last record, and anywhere under
hypothesis, for pcap and pcapng."""

from __future__ import annotations

import io
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from hrc.capture import (
    LINKTYPE_RAW,
    LINKTYPE_USER0,
    CaptureRecord,
    PcapngReader,
    PcapngWriter,
    PcapReader,
    PcapWriter,
    open_capture,
)
from hrc.errors import CaptureError


def write(fmt: str, records: list[CaptureRecord]) -> tuple[bytes, list[int]]:
    """The file and the offset where each record ends (``ends[i]`` for record i)."""
    buf = io.BytesIO()
    ends: list[int] = []
    if fmt == "pcap":
        w: PcapWriter | PcapngWriter = PcapWriter(buf, LINKTYPE_RAW)
    else:
        w = PcapngWriter(buf, (LINKTYPE_RAW, LINKTYPE_USER0))
    for r in records:
        w.write(r)
        w.flush()
        ends.append(len(buf.getvalue()))
    w.close()
    return buf.getvalue(), ends


def recs(n: int, lt: int = LINKTYPE_RAW) -> list[CaptureRecord]:
    return [CaptureRecord(1000 * (i + 1), lt, bytes([i]) * (5 + 3 * i)) for i in range(n)]


@pytest.mark.parametrize("fmt", ["pcap", "pcapng"])
def test_every_cut_of_the_last_record_keeps_the_others_and_warns_once(fmt: str) -> None:
    records = recs(4)
    data, ends = write(fmt, records)
    for cut in range(ends[-2], len(data) + 1):
        warned: list[str] = []
        reader = open_capture(io.BytesIO(data[:cut]), warn=warned.append)
        got = list(reader)
        complete = cut == len(data)
        assert got == (records if complete else records[:-1]), cut
        mid = cut not in (ends[-2], len(data))
        assert len(warned) == int(mid), cut
        assert reader.truncated is mid and reader.warning == (warned[0] if mid else ""), cut
        if mid:
            assert warned[0].startswith(("truncated_record: ", "truncated_block: "))
            assert f"offset {ends[-2]}" in warned[0]  # where the cut record starts
            with pytest.raises(CaptureError) as info:  # without warn: an error, after the rest
                list(open_capture(io.BytesIO(data[:cut])))
            assert info.value.reason.startswith("truncated_")


@pytest.mark.parametrize(("fmt", "reader"), [("pcap", PcapReader), ("pcapng", PcapngReader)])
def test_the_readers_take_warn_directly(fmt: str, reader: type[PcapReader | PcapngReader]) -> None:
    data, _ = write(fmt, recs(2))
    warned: list[str] = []
    r = reader(io.BytesIO(data[:-3]), warn=warned.append)
    assert list(r) == recs(2)[:1] and len(warned) == 1 and r.truncated


def test_corruption_is_not_forgiven_by_warn() -> None:
    data, ends = write("pcap", recs(3))
    bad = bytearray(data)
    struct.pack_into("<I", bad, ends[0] + 8, 0x7FFFFFFF)  # record 2 claims 2 GB
    warned: list[str] = []
    reader = open_capture(io.BytesIO(bytes(bad)), warn=warned.append)
    with pytest.raises(CaptureError) as info:
        list(reader)
    assert info.value.reason == "bad_caplen" and warned == []


def boundaries(blob: bytes, fmt: str) -> list[int]:
    """Every offset where the file may end cleanly: after the header and each block/record."""
    if fmt == "pcap":
        out, off = [24], 24
        while off < len(blob):
            off += 16 + struct.unpack_from("<I", blob, off + 8)[0]
            out.append(off)
        return out
    out, off = [], 0
    while off < len(blob):
        off += struct.unpack_from("<I", blob, off + 4)[0]
        out.append(off)
    return out


@given(
    st.sampled_from(["pcap", "pcapng"]),
    st.lists(st.binary(max_size=40), min_size=1, max_size=6),
    st.data(),
)
def test_a_cut_anywhere_returns_exactly_the_complete_records(
    fmt: str, payloads: list[bytes], data: st.DataObject
) -> None:
    records = [CaptureRecord(10 * (i + 1), LINKTYPE_RAW, p) for i, p in enumerate(payloads)]
    blob, ends = write(fmt, records)
    clean = boundaries(blob, fmt)
    cut = data.draw(st.integers(0, len(blob)))
    warned: list[str] = []
    if cut < clean[0]:  # inside the file's own header: nothing to keep, an error
        with pytest.raises(CaptureError) as info:
            open_capture(io.BytesIO(blob[:cut]), warn=warned.append)
        assert info.value.reason == "truncated_header"
        return
    reader = open_capture(io.BytesIO(blob[:cut]), warn=warned.append)
    assert list(reader) == [r for r, end in zip(records, ends, strict=True) if end <= cut]
    assert len(warned) == (0 if cut in clean else 1)
