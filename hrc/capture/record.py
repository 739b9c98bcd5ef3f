"""One captured record: a timestamp, a link type and the bytes seen."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class CaptureRecord:
    """A record as stored in a capture file.

    ``t_ns`` is integer nanoseconds (Unix epoch or any other clock, as the
    writer chose) and never a float: a float second loses nanoseconds at
    epoch scale, so round trips through ns files would not be exact.
    ``orig_len`` is the length on the wire when the capture was cut short
    (snaplen); ``None`` means the record is complete (``len(data)``).
    """

    t_ns: int
    linktype: int
    data: bytes
    orig_len: int | None = None

    def __post_init__(self) -> None:
        # bool is an int subclass; a float here would silently lose precision later.
        if not isinstance(self.t_ns, int) or isinstance(self.t_ns, bool):
            raise TypeError(f"t_ns must be int nanoseconds, got {type(self.t_ns).__name__}")

    @property
    def t(self) -> float:
        """Timestamp in float seconds, for display and arithmetic that tolerates rounding."""
        return self.t_ns / 1e9

    @property
    def wire_len(self) -> int:
        """Length of the record before any snaplen truncation."""
        return len(self.data) if self.orig_len is None else self.orig_len
