"""Wire protocol v1 constants (see protocol/SPEC.md)."""

from __future__ import annotations

import enum
from typing import Final

MAGIC: Final[bytes] = b"HR"
VERSION: Final[int] = 1
#: Default UDP port of the human daemon (FRAME source, CONTROL server).
DEFAULT_PORT: Final[int] = 47700

FRAME_SIZE: Final[int] = 124
TRAILER_SIZE: Final[int] = 8
CONTROL_HEADER_SIZE: Final[int] = 16
CONTROL_MAX_BODY: Final[int] = 1024
CONTROL_MAX_SIZE: Final[int] = CONTROL_HEADER_SIZE + CONTROL_MAX_BODY + TRAILER_SIZE


class Kind(enum.IntEnum):
    FRAME = 1
    CONTROL = 2


class TrailerKind(enum.IntEnum):
    """What the 8-byte trailer holds."""

    CRC32 = 0  # zlib CRC-32 of everything before the trailer, then 4 zero bytes
    MAC = 1  # keyed MAC (reserved for the authenticated mode)


class FrameFlags(enum.IntFlag):
    NONE = 0
    #: No mocap sample has been received yet: positions are zero, markers lost.
    MOCAP_NONE = 0x01
    #: The newest mocap sample is older than the sender's staleness horizon.
    MOCAP_STALE = 0x02
    #: The glove framer lost phase and resynchronised just before this frame.
    GLOVE_RESYNC = 0x04


FRAME_FLAGS_MASK: Final[int] = 0x07


class MarkerState(enum.IntEnum):
    """Per-marker state, 2 bits each in the FRAME's marker-state word."""

    SEEN = 0
    EXTRAPOLATED = 1
    LOST = 2
