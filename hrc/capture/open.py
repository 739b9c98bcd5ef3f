"""Open a capture whatever its format, and read raw (untimed) serial dumps."""

from __future__ import annotations

import enum
import os
import stat
from collections.abc import Collection, Iterator
from typing import NamedTuple

from hrc.capture._stream import ByteSource, CaptureSource, Warn
from hrc.capture.pcap import PcapReader, PcapWriter, pcap_magic
from hrc.capture.pcapng import SHB_TYPE_BYTES, PcapngReader, PcapngWriter
from hrc.errors import CaptureError, ConfigError

CaptureReader = PcapReader | PcapngReader


class CaptureFormat(enum.StrEnum):
    PCAP = "pcap"
    PCAPNG = "pcapng"


def sniff_format(head: bytes) -> CaptureFormat | None:
    """The format whose magic number starts ``head`` (4 bytes suffice), if any."""
    if pcap_magic(head) is not None:
        return CaptureFormat.PCAP
    if head[:4] == SHB_TYPE_BYTES:
        return CaptureFormat.PCAPNG
    return None


def format_for_path(path: str | os.PathLike[str], linktypes: Collection[int]) -> CaptureFormat:
    """The format a capture written to ``path`` gets, named by its extension.

    ``.pcapng`` is pcapng; ``.pcap`` is classic pcap, which holds one link type
    per file, so it is refused (``ConfigError``, to be raised at start-up) when
    ``linktypes`` -- every link type the writer may record -- has several. A
    device or pipe (``/dev/full``, a FIFO to tshark) has no name to go by: pcapng.
    Any other name is refused rather than silently given a format it does not say.
    """
    name = os.fspath(path)
    ext = os.path.splitext(name)[1].lower()
    if ext == ".pcapng":
        return CaptureFormat.PCAPNG
    kinds = sorted(set(linktypes))
    if ext == ".pcap":
        if len(kinds) <= 1:
            return CaptureFormat.PCAP
        raise ConfigError(
            f"classic pcap holds one link type and this capture records {len(kinds)}"
            f" ({', '.join(map(str, kinds))}): name it .pcapng",
            source=name,
        )
    try:
        mode = os.stat(name).st_mode
    except OSError:
        mode = 0
    if mode and not stat.S_ISREG(mode) and not stat.S_ISDIR(mode):
        return CaptureFormat.PCAPNG
    raise ConfigError(
        f"the capture format is named by the extension: .pcapng (or .pcap), not {ext or 'none'}",
        source=name,
    )


def open_writer(
    path: str | os.PathLike[str], linktypes: Collection[int]
) -> PcapWriter | PcapngWriter:
    """A writer for ``path`` in the format its name says (:func:`format_for_path`);
    ``ConfigError`` before the file is created when the name says no format."""
    kinds = sorted(set(linktypes))
    if format_for_path(path, kinds) is CaptureFormat.PCAP:
        return PcapWriter(path, kinds[0])
    return PcapngWriter(path, kinds)


def open_capture(
    source: CaptureSource, *, strict: bool = True, warn: Warn | None = None
) -> CaptureReader:
    """A reader for a pcap (either byte order, µs or ns) or pcapng file.

    The result iterates ``CaptureRecord``s and is a context manager; a file it
    opened is closed when iteration ends. Anything that is not a capture raises
    ``CaptureError("unknown_format")``: raw serial dumps carry no timestamps and
    are read with ``iter_raw_chunks`` instead.

    A truncated last record (a recorder killed, a full disk) raises after the
    complete records, or with ``warn`` ends them and calls ``warn(message)``.
    """
    src = ByteSource(source)
    try:
        head = src.read(4)
        src.unread(head)
        fmt = sniff_format(head)
        if fmt is CaptureFormat.PCAP:
            return PcapReader(src, strict=strict, warn=warn)
        if fmt is CaptureFormat.PCAPNG:
            return PcapngReader(src, strict=strict, warn=warn)
        if len(head) < 4:
            raise CaptureError("truncated_header", f"file is {len(head)} bytes")
        raise CaptureError(
            "unknown_format",
            f"first bytes 0x{head.hex()} are neither pcap nor pcapng"
            " (a raw serial dump? read it with iter_raw_chunks)",
        )
    except BaseException:
        src.close()
        raise


def iter_raw_chunks(path: str | os.PathLike[str], chunk_size: int = 4096) -> Iterator[bytes]:
    """The bytes of a raw dump (no framing, no timing), ``chunk_size`` at a time."""
    if chunk_size <= 0:
        raise ValueError(f"chunk_size must be positive, got {chunk_size}")
    with open(path, "rb") as f:
        while chunk := f.read(chunk_size):
            yield chunk


class RawChunk(NamedTuple):
    """A piece of a raw dump, shaped like a ``(t_ns, data)`` pair: a dump has no time."""

    t_ns: None
    data: bytes


def read_raw_dump(path: str | os.PathLike[str], chunk: int = 4096) -> Iterator[RawChunk]:
    """``iter_raw_chunks`` as ``(None, data)`` pairs, for code that unpacks pairs."""
    for data in iter_raw_chunks(path, chunk):
        yield RawChunk(None, data)
