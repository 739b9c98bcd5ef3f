"""The 8-byte integrity/authentication trailer that ends every datagram.

v1 ships the CRC-32 trailer; a keyed MAC uses the same slot and the same
interface, selected by the header's trailer-kind byte.
"""

from __future__ import annotations

import struct
import zlib
from typing import Final, Protocol

from hrc.wire.constants import TRAILER_SIZE, TrailerKind

_CRC = struct.Struct("<I4x")


class Trailer(Protocol):
    """Seals a datagram body and verifies a received one."""

    @property
    def kind(self) -> TrailerKind: ...

    def seal(self, body: bytes) -> bytes:
        """The trailer bytes for ``body`` (everything before the trailer)."""
        ...

    def verify(self, body: bytes | memoryview, trailer: bytes | memoryview) -> bool:
        """Whether ``trailer`` is right for ``body``."""
        ...


class Crc32Trailer:
    """zlib CRC-32 of the body, little-endian, then four zero bytes.

    Detects corruption, not forgery: any host can compute it.
    """

    kind: Final = TrailerKind.CRC32

    def seal(self, body: bytes) -> bytes:
        return _CRC.pack(zlib.crc32(body))

    def verify(self, body: bytes | memoryview, trailer: bytes | memoryview) -> bool:
        if len(trailer) != TRAILER_SIZE:
            return False
        return bytes(trailer) == _CRC.pack(zlib.crc32(body))


CRC32: Final = Crc32Trailer()
