"""Capture files: pcap and pcapng reading and writing, and timed replay.

Glove serial reads (link type 147), mocap frames (148) and UDP datagrams (101)
are stored as ``CaptureRecord``s with integer-ns timestamps (docs/captures.md).
"""

from __future__ import annotations

from hrc.capture.linktype import LINKTYPE_RAW, LINKTYPE_USER0, LINKTYPE_USER1, LinkType
from hrc.capture.open import (
    CaptureFormat,
    CaptureReader,
    RawChunk,
    format_for_path,
    iter_raw_chunks,
    open_capture,
    read_raw_dump,
    sniff_format,
)
from hrc.capture.pcap import PcapReader, PcapWriter
from hrc.capture.pcapng import Interface, PcapngReader, PcapngWriter
from hrc.capture.record import CaptureRecord
from hrc.capture.replay import RecordSync, areplay

__all__ = [
    "LINKTYPE_RAW",
    "LINKTYPE_USER0",
    "LINKTYPE_USER1",
    "CaptureFormat",
    "CaptureReader",
    "CaptureRecord",
    "Interface",
    "LinkType",
    "PcapReader",
    "PcapWriter",
    "PcapngReader",
    "PcapngWriter",
    "RawChunk",
    "RecordSync",
    "areplay",
    "format_for_path",
    "iter_raw_chunks",
    "open_capture",
    "read_raw_dump",
    "sniff_format",
]
