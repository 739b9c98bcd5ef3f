"""Plumbing shared by the capture readers: exact reads and the iterator contract."""

from __future__ import annotations

import os
from collections.abc import Callable, Generator, Iterator
from types import TracebackType
from typing import BinaryIO, Final, Literal, Self

from hrc.capture.record import CaptureRecord
from hrc.errors import CaptureError

#: Anything a reader or writer accepts as its file.
CaptureSource = str | os.PathLike[str] | BinaryIO
ByteOrder = Literal["little", "big"]
#: Told what a truncated tail was, instead of an error (``warn=``).
Warn = Callable[[str], None]

#: No single record or block may claim more than this: larger lengths are corruption.
MAX_RECORD_LEN: Final[int] = 256 * 1024 * 1024
# Reads are chunked so that a corrupt length never makes us allocate it up front.
_READ_CHUNK: Final = 1 << 20


class ByteSource:
    """A binary file read with "up to n bytes, fewer only at EOF" semantics and push-back."""

    __slots__ = ("_file", "_owned", "_pending", "offset")

    def __init__(self, source: CaptureSource) -> None:
        if isinstance(source, str | os.PathLike):
            self._file: BinaryIO = open(source, "rb")  # noqa: SIM115 - closed by close()
            self._owned = True
        else:
            self._file = source
            self._owned = False
        self._pending = b""
        #: Bytes consumed so far, for error messages.
        self.offset = 0

    def read(self, n: int) -> bytes:
        parts: list[bytes] = []
        if self._pending:
            parts.append(self._pending[:n])
            self._pending = self._pending[n:]
        remaining = n - len(parts[0]) if parts else n
        while remaining > 0:
            chunk = self._file.read(min(remaining, _READ_CHUNK))
            if not chunk:
                break
            parts.append(chunk)
            remaining -= len(chunk)
        data = b"".join(parts)
        self.offset += len(data)
        return data

    def unread(self, data: bytes) -> None:
        self._pending = data + self._pending
        self.offset -= len(data)

    def close(self) -> None:
        # A caller's stream stays open: whoever opened it closes it.
        if self._owned:
            self._file.close()


def as_source(file: CaptureSource | ByteSource) -> ByteSource:
    return file if isinstance(file, ByteSource) else ByteSource(file)


class RecordStream:
    """Base of the readers: an iterator of records that is also a context manager.

    Subclasses implement ``_records``. A truncated tail is reported after every
    complete record has been yielded, so no recorded data is lost to the error.
    """

    def __init__(self, source: ByteSource, *, strict: bool, warn: Warn | None = None) -> None:
        self._src = source
        # A warning callback means the caller wants the complete records, not an error.
        self.strict = strict and warn is None
        self._warn = warn
        #: True once a truncated tail was met (only observable with ``strict=False``).
        self.truncated = False
        #: What was cut and where (``truncated_block: block at offset N: ...``), for the
        #: warning a tool prints after the complete records; "" while nothing was.
        self.warning = ""
        self._it: Generator[CaptureRecord, None, None] | None = None
        self._closed = False

    def _records(self) -> Iterator[CaptureRecord]:
        raise NotImplementedError

    def _truncated(self, reason: str, detail: str) -> None:
        self.truncated = True
        self.warning = f"{reason}: {detail}"
        if self._warn is not None:
            self._warn(self.warning)
        if self.strict:
            raise CaptureError(reason, detail)

    def __iter__(self) -> Self:
        return self

    def __next__(self) -> CaptureRecord:
        if self._it is None:
            if self._closed:
                raise StopIteration
            self._it = self._drain()
        return next(self._it)

    def _drain(self) -> Generator[CaptureRecord, None, None]:
        try:
            yield from self._records()
        finally:
            self._src.close()

    def close(self) -> None:
        """Stop iterating and close the file if the reader opened it."""
        self._closed = True
        if self._it is not None:
            self._it.close()
        self._src.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


WriteItem = CaptureRecord | tuple[int, bytes]


def to_record(item: WriteItem, linktype: int) -> CaptureRecord:
    """A writer's input as a record; a ``(t_ns, data)`` pair gets ``linktype``."""
    if isinstance(item, CaptureRecord):
        return item
    t_ns, data = item
    return CaptureRecord(t_ns, linktype, bytes(data))


def clip(record: CaptureRecord, snaplen: int, t_limit: int) -> tuple[bytes, int]:
    """Validate a record for writing; return the stored bytes and the wire length.

    Bytes past ``snaplen`` are cut, as a capture would; ``orig_len`` keeps the truth.
    """
    if not 0 <= record.t_ns < t_limit:
        raise ValueError(f"t_ns {record.t_ns} outside the format's range [0, {t_limit})")
    wire_len = record.wire_len
    if not len(record.data) <= wire_len <= 0xFFFFFFFF:
        raise ValueError(f"orig_len {wire_len} must be in [len(data)={len(record.data)}, 2**32)")
    return record.data[:snaplen], wire_len


class RecordSink:
    """Base of the writers: owns the output file if it opened it, and is a context manager."""

    def __init__(self, file: CaptureSource) -> None:
        if isinstance(file, str | os.PathLike):
            self._file: BinaryIO = open(file, "wb")  # noqa: SIM115 - closed by close()
            self._owned = True
        else:
            self._file = file
            self._owned = False
        self.closed = False

    def _emit(self, data: bytes) -> None:
        if self.closed:
            raise ValueError("write to a closed capture writer")
        self._file.write(data)

    def flush(self) -> None:
        self._file.flush()

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        # A caller's stream stays open (it may be a BytesIO it still reads), but flushed.
        if self._owned:
            self._file.close()
        else:
            self._file.flush()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
