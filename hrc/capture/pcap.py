"""Classic libpcap files: reader (both byte orders, µs and ns) and writer.

Layout: a 24-byte file header, then per record a 16-byte header (seconds,
fraction, captured length, original length) and the captured bytes. The magic
number fixes both the byte order and whether the fraction is µs or ns.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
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
from hrc.capture.record import CaptureRecord
from hrc.errors import CaptureError

MAGIC_USEC: Final[int] = 0xA1B2C3D4
MAGIC_NSEC: Final[int] = 0xA1B23C4D
VERSION: Final[tuple[int, int]] = (2, 4)
DEFAULT_SNAPLEN: Final[int] = 262144
HEADER_SIZE: Final[int] = 24
RECORD_HEADER_SIZE: Final[int] = 16

# The file's first four bytes -> (byte order, nanosecond).
_MAGICS: Final[dict[bytes, tuple[ByteOrder, bool]]] = {
    struct.pack("<I", MAGIC_USEC): ("little", False),
    struct.pack(">I", MAGIC_USEC): ("big", False),
    struct.pack("<I", MAGIC_NSEC): ("little", True),
    struct.pack(">I", MAGIC_NSEC): ("big", True),
}
_PREFIX: Final[dict[ByteOrder, str]] = {"little": "<", "big": ">"}
# Upper bits of the link-type field carry FCS information, not the link type.
_LINKTYPE_MASK: Final = 0x0FFFFFFF
# Seconds are an unsigned 32-bit field.
_T_LIMIT_NS: Final = (1 << 32) * 1_000_000_000


def pcap_magic(head: bytes) -> tuple[ByteOrder, bool] | None:
    """``(byte order, nanosecond)`` if ``head`` starts with a pcap magic number."""
    return _MAGICS.get(bytes(head[:4]))


class PcapReader(RecordStream):
    """Iterate the records of a classic pcap file.

    The header is read (and checked) on construction. Every defect raises
    ``CaptureError``; a truncated last record is raised only after all complete
    records were yielded, or, with ``strict=False``, ends iteration quietly and
    sets ``truncated`` and ``warning``; ``warn`` (implies ``strict=False``) is
    also called with the warning.
    """

    def __init__(
        self, file: CaptureSource | ByteSource, *, strict: bool = True, warn: Warn | None = None
    ) -> None:
        super().__init__(as_source(file), strict=strict, warn=warn)
        try:
            self._read_header()
        except BaseException:
            self._src.close()
            raise

    def _read_header(self) -> None:
        head = self._src.read(HEADER_SIZE)
        magic = pcap_magic(head)
        if magic is None:
            if len(head) < 4:
                raise CaptureError("truncated_header", f"file is {len(head)} bytes")
            raise CaptureError("bad_magic", f"0x{head[:4].hex()} is not a pcap magic number")
        if len(head) < HEADER_SIZE:
            raise CaptureError("truncated_header", f"{len(head)} of {HEADER_SIZE} header bytes")
        self.byte_order: ByteOrder = magic[0]
        self.nanosecond: bool = magic[1]
        prefix = _PREFIX[self.byte_order]
        major, minor, _zone, _sigfigs, snaplen, network = struct.unpack(prefix + "HHiIII", head[4:])
        if major != VERSION[0]:
            raise CaptureError("bad_version", f"pcap version {major}.{minor}")
        self.version: tuple[int, int] = (major, minor)
        self.snaplen: int = snaplen
        self.linktype: int = network & _LINKTYPE_MASK
        self._rec = struct.Struct(prefix + "IIII")

    def _records(self) -> Iterator[CaptureRecord]:
        src, rec, linktype = self._src, self._rec, self.linktype
        scale = 1 if self.nanosecond else 1000
        # snaplen 0 is written by some tools for "unlimited".
        limit = min(self.snaplen or MAX_RECORD_LEN, MAX_RECORD_LEN)
        while True:
            at = src.offset
            head = src.read(RECORD_HEADER_SIZE)
            if not head:
                return
            if len(head) < RECORD_HEADER_SIZE:
                self._truncated(
                    "truncated_record",
                    f"record header at offset {at}: {len(head)} of {RECORD_HEADER_SIZE} bytes",
                )
                return
            sec, frac, caplen, orig_len = rec.unpack(head)
            if caplen > limit:
                raise CaptureError(
                    "bad_caplen",
                    f"record at offset {at} claims {caplen} bytes (snaplen {self.snaplen})",
                )
            data = src.read(caplen)
            if len(data) < caplen:
                self._truncated(
                    "truncated_record",
                    f"record at offset {at}: {len(data)} of {caplen} data bytes",
                )
                return
            yield CaptureRecord(
                sec * 1_000_000_000 + frac * scale,
                linktype,
                data,
                None if orig_len == caplen else orig_len,
            )


class PcapWriter(RecordSink):
    """Write a classic pcap file, little-endian, ns magic unless ``nanosecond=False``.

    Microsecond files floor ``t_ns`` to the microsecond. Data past ``snaplen``
    is cut and the record's ``orig_len`` says how long it was.
    """

    def __init__(
        self,
        file: CaptureSource,
        linktype: int,
        *,
        nanosecond: bool = True,
        snaplen: int = DEFAULT_SNAPLEN,
    ) -> None:
        if not 0 <= linktype <= _LINKTYPE_MASK:
            raise ValueError(f"linktype {linktype} out of range")
        if not 0 < snaplen <= MAX_RECORD_LEN:
            raise ValueError(f"snaplen {snaplen} must be in (0, {MAX_RECORD_LEN}]")
        super().__init__(file)
        self.linktype = linktype
        self.nanosecond = nanosecond
        self.snaplen = snaplen
        self._rec = struct.Struct("<IIII")
        magic = MAGIC_NSEC if nanosecond else MAGIC_USEC
        self._emit(struct.pack("<IHHiIII", magic, *VERSION, 0, 0, snaplen, linktype))

    def write(self, item: WriteItem) -> None:
        """Append a record, or a ``(t_ns, data)`` pair, which gets the file's link type."""
        record = to_record(item, self.linktype)
        if record.linktype != self.linktype:
            raise ValueError(
                f"record linktype {record.linktype} in a pcap file of linktype {self.linktype}"
                " (one link type per pcap file; use PcapngWriter to mix)"
            )
        data, wire_len = clip(record, self.snaplen, _T_LIMIT_NS)
        sec, frac = divmod(record.t_ns, 1_000_000_000)
        if not self.nanosecond:
            frac //= 1000
        self._emit(self._rec.pack(sec, frac, len(data), wire_len) + data)
