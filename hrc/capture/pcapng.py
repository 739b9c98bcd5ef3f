"""pcapng files: a small reader and writer, by hand.

The reader handles sections in either byte order, interfaces with their own
link type, ``if_tsresol`` and ``if_tsoffset``, and Enhanced, Simple and
obsolete Packet Blocks; every other block type is skipped. The writer emits one
little-endian section, one interface per link type used, and Enhanced Packet
Blocks.
"""

from __future__ import annotations

import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Final

from hrc.capture._stream import (
    MAX_RECORD_LEN,
    ByteOrder,
    ByteSource,
    CaptureSource,
    RecordSink,
    RecordStream,
    Warn,
    WriteItem,
    as_source,
    clip,
    to_record,
)
from hrc.capture.pcap import DEFAULT_SNAPLEN
from hrc.capture.record import CaptureRecord
from hrc.errors import CaptureError

BT_SHB: Final[int] = 0x0A0D0D0A
BT_IDB: Final[int] = 0x00000001
BT_PB: Final[int] = 0x00000002  # obsolete Packet Block
BT_SPB: Final[int] = 0x00000003
BT_EPB: Final[int] = 0x00000006
BYTE_ORDER_MAGIC: Final[int] = 0x1A2B3C4D
VERSION: Final[tuple[int, int]] = (1, 0)

OPT_ENDOFOPT: Final[int] = 0
IF_TSRESOL: Final[int] = 9
IF_TSOFFSET: Final[int] = 14
TSRESOL_USEC: Final[int] = 6  # the default when an interface has no if_tsresol
TSRESOL_NSEC: Final[int] = 9

# SHB's block type reads the same in both byte orders; its magic then tells them apart.
SHB_TYPE_BYTES: Final[bytes] = struct.pack("<I", BT_SHB)
_ORDER_MAGIC: Final[dict[bytes, ByteOrder]] = {
    struct.pack("<I", BYTE_ORDER_MAGIC): "little",
    struct.pack(">I", BYTE_ORDER_MAGIC): "big",
}
_PREFIX: Final[dict[ByteOrder, str]] = {"little": "<", "big": ">"}
_MIN_BLOCK: Final = 12
# EPB timestamps are 64-bit units; the writer uses ns units.
_T_LIMIT_NS: Final = 1 << 64


def _pad4(n: int) -> int:
    return (n + 3) & ~3


@dataclass(frozen=True, slots=True)
class Interface:
    """An Interface Description Block: what its packets are and how to read their time."""

    linktype: int
    snaplen: int
    #: if_tsresol: bit 7 clear = 10**-v seconds per unit, set = 2**-(v & 0x7f).
    ts_resol: int = TSRESOL_USEC
    #: if_tsoffset: seconds added to every timestamp.
    ts_offset_s: int = 0

    def to_ns(self, ts: int) -> int:
        """Timestamp units -> integer ns (floored when the unit is finer than 1 ns)."""
        r = self.ts_resol
        if r & 0x80:
            ns = (ts * 1_000_000_000) >> (r & 0x7F)
        elif r <= 9:
            ns = ts * 10 ** (9 - r)
        else:
            ns = ts // 10 ** (r - 9)
        return ns + self.ts_offset_s * 1_000_000_000


class _TruncatedError(Exception):
    """A block runs past the end of the file."""


class PcapngReader(RecordStream):
    """Iterate the packets of a pcapng file as records carrying their interface's link type.

    The first Section Header Block is read (and checked) on construction.
    ``interfaces`` lists the current section's interfaces, ``byte_order`` its
    byte order. Defects raise ``CaptureError``; a truncated last block is
    raised only after all complete records were yielded, or, with
    ``strict=False``, ends iteration quietly and sets ``truncated`` and
    ``warning``; ``warn`` (implies ``strict=False``) is also called with it.
    SPBs carry no timestamp: their records reuse the latest timestamp seen in
    the section (0 before any), which keeps replay order monotonic.
    """

    def __init__(
        self, file: CaptureSource | ByteSource, *, strict: bool = True, warn: Warn | None = None
    ) -> None:
        super().__init__(as_source(file), strict=strict, warn=warn)
        self.interfaces: list[Interface] = []
        self.byte_order: ByteOrder = "little"
        self._last_t_ns = 0
        try:
            head = self._src.read(4)
            self._src.unread(head)
            if head != SHB_TYPE_BYTES:
                if SHB_TYPE_BYTES.startswith(head):
                    raise CaptureError("truncated_header", f"file is {len(head)} bytes")
                raise CaptureError("bad_magic", f"0x{head.hex()} is not a pcapng section header")
            try:
                block = self._read_block()
            except _TruncatedError as e:
                raise CaptureError("truncated_header", str(e)) from None
            assert block is not None
            self._handle_shb(block[1])
        except BaseException:
            self._src.close()
            raise

    @property
    def linktypes(self) -> list[int]:
        return [i.linktype for i in self.interfaces]

    def _read_block(self) -> tuple[int, bytes] | None:
        """``(type, body)`` of the next block, ``None`` at a clean end of file."""
        src = self._src
        at = src.offset
        head = src.read(8)
        if not head:
            return None
        if len(head) < 8:
            raise _TruncatedError(f"block header at offset {at}: {len(head)} of 8 bytes")
        order = self.byte_order
        if head[:4] == SHB_TYPE_BYTES:
            magic = src.read(4)
            src.unread(magic)
            if len(magic) < 4:
                raise _TruncatedError(f"section header at offset {at}: no byte-order magic")
            new_order = _ORDER_MAGIC.get(magic)
            if new_order is None:
                raise CaptureError("bad_magic", f"byte-order magic 0x{magic.hex()} at offset {at}")
            order = new_order
        prefix = _PREFIX[order]
        btype, total = struct.unpack(prefix + "II", head)
        if total < _MIN_BLOCK or total % 4 or total > MAX_RECORD_LEN:
            raise CaptureError("bad_block_length", f"block at offset {at} claims {total} bytes")
        rest = src.read(total - 8)
        if len(rest) < total - 8:
            raise _TruncatedError(f"block at offset {at}: {8 + len(rest)} of {total} bytes")
        (trailer,) = struct.unpack(prefix + "I", rest[-4:])
        if trailer != total:
            raise CaptureError(
                "bad_block_length", f"block at offset {at}: lengths {total} and {trailer} differ"
            )
        # Only a complete SHB switches the byte order.
        self.byte_order = order
        return btype, rest[:-4]

    def _options(self, body: bytes) -> Iterator[tuple[int, bytes]]:
        prefix = _PREFIX[self.byte_order]
        off = 0
        while off + 4 <= len(body):
            code, length = struct.unpack_from(prefix + "HH", body, off)
            if code == OPT_ENDOFOPT:
                return
            value = body[off + 4 : off + 4 + length]
            if len(value) < length:
                raise CaptureError("bad_option", f"option {code} runs past its block")
            yield code, value
            off += 4 + _pad4(length)

    def _handle_shb(self, body: bytes) -> None:
        if len(body) < 16:
            raise CaptureError("bad_block", f"section header body is {len(body)} bytes")
        major, minor = struct.unpack_from(_PREFIX[self.byte_order] + "HH", body, 4)
        if major != VERSION[0]:
            raise CaptureError("bad_version", f"pcapng version {major}.{minor}")
        self.interfaces = []
        self._last_t_ns = 0

    def _handle_idb(self, body: bytes) -> None:
        prefix = _PREFIX[self.byte_order]
        if len(body) < 8:
            raise CaptureError("bad_block", f"interface block body is {len(body)} bytes")
        linktype, _reserved, snaplen = struct.unpack_from(prefix + "HHI", body)
        resol, offset_s = TSRESOL_USEC, 0
        for code, value in self._options(body[8:]):
            if code == IF_TSRESOL and value:
                resol = value[0]
            elif code == IF_TSOFFSET and len(value) >= 8:
                (offset_s,) = struct.unpack_from(prefix + "q", value)
        self.interfaces.append(Interface(linktype, snaplen, resol, offset_s))

    def _interface(self, if_id: int) -> Interface:
        if if_id >= len(self.interfaces):
            raise CaptureError(
                "unknown_interface", f"interface {if_id} of {len(self.interfaces)} declared"
            )
        return self.interfaces[if_id]

    def _packet(self, body: bytes, fmt: str) -> CaptureRecord:
        # EPB and the obsolete PB differ only in the width of the interface id.
        head = struct.Struct(_PREFIX[self.byte_order] + fmt)
        if len(body) < head.size:
            raise CaptureError("bad_block", f"packet block body is {len(body)} bytes")
        if_id, hi, lo, caplen, orig_len = head.unpack_from(body)
        iface = self._interface(if_id)
        if caplen > len(body) - head.size:
            raise CaptureError(
                "bad_caplen", f"packet claims {caplen} bytes in a {len(body)}-byte block"
            )
        t_ns = iface.to_ns((hi << 32) | lo)
        self._last_t_ns = t_ns
        data = body[head.size : head.size + caplen]
        return CaptureRecord(t_ns, iface.linktype, data, None if orig_len == caplen else orig_len)

    def _simple_packet(self, body: bytes) -> CaptureRecord:
        if len(body) < 4:
            raise CaptureError("bad_block", f"simple packet body is {len(body)} bytes")
        iface = self._interface(0)
        (orig_len,) = struct.unpack_from(_PREFIX[self.byte_order] + "I", body)
        # No captured-length field: it is the smallest of wire length, snaplen and room.
        caplen = min(orig_len, len(body) - 4, iface.snaplen or MAX_RECORD_LEN)
        data = body[4 : 4 + caplen]
        return CaptureRecord(
            self._last_t_ns, iface.linktype, data, None if orig_len == caplen else orig_len
        )

    def _records(self) -> Iterator[CaptureRecord]:
        while True:
            try:
                block = self._read_block()
            except _TruncatedError as e:
                self._truncated("truncated_block", str(e))
                return
            if block is None:
                return
            btype, body = block
            if btype == BT_EPB:
                yield self._packet(body, "IIIII")
            elif btype == BT_SPB:
                yield self._simple_packet(body)
            elif btype == BT_PB:
                yield self._packet(body, "H2xIIII")
            elif btype == BT_IDB:
                self._handle_idb(body)
            elif btype == BT_SHB:
                self._handle_shb(body)
            # Any other block (statistics, name resolution, custom...) carries no packet.


def _option(code: int, value: bytes) -> bytes:
    return struct.pack("<HH", code, len(value)) + value + b"\0" * (_pad4(len(value)) - len(value))


def _block(btype: int, body: bytes) -> bytes:
    total = 12 + len(body)
    return struct.pack("<II", btype, total) + body + struct.pack("<I", total)


class PcapngWriter(RecordSink):
    """Write a pcapng file: one little-endian section, one interface per link type.

    Interfaces for ``linktypes`` are declared up front (so even an empty file
    describes them); others are added on first use. A ``(t_ns, data)`` pair is
    written on the first interface. Timestamps are ns (``if_tsresol`` = 9)
    unless ``nanosecond=False``, which floors them to µs.
    """

    def __init__(
        self,
        file: CaptureSource,
        linktypes: Iterable[int] = (),
        *,
        nanosecond: bool = True,
        snaplen: int = DEFAULT_SNAPLEN,
    ) -> None:
        if not 0 < snaplen <= MAX_RECORD_LEN:
            raise ValueError(f"snaplen {snaplen} must be in (0, {MAX_RECORD_LEN}]")
        declared = list(linktypes)
        for lt in declared:
            if not 0 <= lt <= 0xFFFF:
                raise ValueError(f"linktype {lt} out of range (pcapng link types are 16-bit)")
        super().__init__(file)
        self.nanosecond = nanosecond
        self.snaplen = snaplen
        self._ids: dict[int, int] = {}
        self._epb = struct.Struct("<IIIII")
        # Section length -1: not computed, readers walk the blocks.
        shb = struct.pack("<IHHq", BYTE_ORDER_MAGIC, *VERSION, -1) + _option(OPT_ENDOFOPT, b"")
        self._emit(_block(BT_SHB, shb))
        for lt in declared:
            self._interface(lt)

    @property
    def linktypes(self) -> list[int]:
        """Link types of the interfaces written so far, by interface id."""
        return list(self._ids)

    def _interface(self, linktype: int) -> int:
        if_id = self._ids.get(linktype)
        if if_id is None:
            if not 0 <= linktype <= 0xFFFF:
                raise ValueError(f"linktype {linktype} out of range (pcapng link types are 16-bit)")
            resol = TSRESOL_NSEC if self.nanosecond else TSRESOL_USEC
            body = (
                struct.pack("<HHI", linktype, 0, self.snaplen)
                + _option(IF_TSRESOL, bytes([resol]))
                + _option(OPT_ENDOFOPT, b"")
            )
            self._emit(_block(BT_IDB, body))
            if_id = self._ids[linktype] = len(self._ids)
        return if_id

    def write(self, item: WriteItem) -> None:
        """Append a record (on its link type's interface) or a ``(t_ns, data)`` pair."""
        if isinstance(item, CaptureRecord):
            record = item
        else:
            if not self._ids:
                raise ValueError("a (t_ns, data) pair needs a linktype declared up front")
            record = to_record(item, next(iter(self._ids)))
        data, wire_len = clip(record, self.snaplen, _T_LIMIT_NS)
        if_id = self._interface(record.linktype)
        ts = record.t_ns if self.nanosecond else record.t_ns // 1000
        body = self._epb.pack(if_id, ts >> 32, ts & 0xFFFFFFFF, len(data), wire_len)
        body += data + b"\0" * (_pad4(len(data)) - len(data))
        self._emit(_block(BT_EPB, body))
