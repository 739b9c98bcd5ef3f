"""The thesis glove's message format (FIELD-NOTES section 1).

A message is ``0xFF`` then five pressure bytes (thumb..pinky, ``analogRead >> 2``,
so 255 is legal payload). The firmware writes every message twice back to back
and then sleeps 10 ms: ~11.5 ms per message, 12 bytes per burst.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

from hrc.fingers import N_FINGERS

HEADER: Final[int] = 0xFF
MESSAGE_SIZE: Final[int] = 1 + N_FINGERS
BURST_SIZE: Final[int] = 2 * MESSAGE_SIZE
#: The byte the host sends to start the stream.
START_BYTE: Final[bytes] = b"1"
#: Nominal firmware period (reads + 12-byte write at 115200 baud + delay(10)).
NOMINAL_PERIOD_S: Final[float] = 0.0115
BAUD: Final[int] = 115200
#: One byte on the wire at 115200 8N1.
BYTE_TIME_S: Final[float] = 10 / BAUD

Pressures = tuple[int, int, int, int, int]


@dataclass(frozen=True, slots=True)
class GloveFrame:
    """One verified glove message.

    ``time`` is the arrival time of the read that completed the frame (the
    caller's clock, seconds), or ``None`` when the input had no timing.
    ``missed`` counts message periods the framer believes were lost just before
    this frame (0 in a clean stream); ``resync`` is set on the first frame after
    the framer lost and regained phase. ``offset`` is the position of the
    burst's first byte in the byte stream since the framer was reset.
    """

    pressures: Pressures
    time: float | None
    missed: int = 0
    resync: bool = False
    offset: int = 0


def encode_burst(pressures: Pressures | tuple[int, ...]) -> bytes:
    """The 12 bytes the firmware writes for one message."""
    if len(pressures) != N_FINGERS or not all(0 <= p <= 255 for p in pressures):
        raise ValueError(f"need {N_FINGERS} pressures in 0..255, got {pressures!r}")
    msg = bytes((HEADER, *pressures))
    return msg + msg
