"""The 8-byte integrity/authentication trailer that ends every datagram.

Kind 0 is a CRC-32 (corruption only); kind 1 is a keyed MAC (SPEC.md section
4.2): one key-id byte and the first 7 bytes of HMAC-SHA256 over every byte
before the trailer followed by that key-id byte. The header's trailer-kind
byte says which one a datagram carries.
"""

from __future__ import annotations

import hashlib
import hmac
import struct
import zlib
from collections.abc import Mapping
from typing import Final, Protocol

from hrc.errors import DecodeError
from hrc.wire.constants import TRAILER_SIZE, TrailerKind

_CRC = struct.Struct("<I4x")

#: Bytes of a MAC key (256 bits, the size of HMAC-SHA256's block-compressed key).
MAC_KEY_SIZE: Final[int] = 32
#: Bytes of the truncated tag in the trailer (56 bits; byte 0 is the key id).
MAC_TAG_SIZE: Final[int] = TRAILER_SIZE - 1


class Trailer(Protocol):
    """Seals a datagram body and verifies a received one."""

    @property
    def kind(self) -> TrailerKind: ...

    def seal(self, body: bytes) -> bytes:
        """The trailer bytes for ``body`` (everything before the trailer)."""
        ...

    def verify(self, body: bytes | memoryview, trailer: bytes | memoryview) -> bool:
        """Whether ``trailer`` is right for ``body``.

        May raise ``DecodeError`` with a more specific reason than
        ``bad_trailer`` (the MAC trailer's ``unknown_key``).
        """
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


def mac_tag(key: bytes, key_id: int, body: bytes | memoryview) -> bytes:
    """The 7-byte tag: HMAC-SHA256(key, body || key_id) truncated (SPEC.md 4.2)."""
    mac = hmac.new(key, body, hashlib.sha256)
    mac.update(bytes((key_id,)))  # binds the id: a tag cannot be moved to another key's id
    return mac.digest()[:MAC_TAG_SIZE]


class MacTrailer:
    """Keyed MAC trailer: seals with the current key, verifies with any key in the ring.

    ``keys`` maps key id (0..255) to a 32-byte secret; during a rotation it
    holds two (current and previous, or current and next). ``send_id`` picks
    the key that seals; it must be in ``keys``.
    """

    kind: Final = TrailerKind.MAC

    def __init__(self, keys: Mapping[int, bytes], send_id: int) -> None:
        if not keys:
            raise ValueError("a MAC trailer needs at least one key")
        for kid, key in keys.items():
            if not 0 <= kid <= 255:
                raise ValueError(f"key id {kid} is outside 0..255")
            if len(key) != MAC_KEY_SIZE:
                raise ValueError(f"key {kid} is {len(key)} bytes, a MAC key is {MAC_KEY_SIZE}")
        if send_id not in keys:
            raise ValueError(f"send key id {send_id} is not among the keys {sorted(keys)}")
        self._keys: dict[int, bytes] = {int(k): bytes(v) for k, v in keys.items()}
        self.send_id = send_id

    @property
    def key_ids(self) -> tuple[int, ...]:
        """The ids this trailer accepts (never the secrets)."""
        return tuple(sorted(self._keys))

    def seal(self, body: bytes) -> bytes:
        return bytes((self.send_id,)) + mac_tag(self._keys[self.send_id], self.send_id, body)

    def verify(self, body: bytes | memoryview, trailer: bytes | memoryview) -> bool:
        if len(trailer) != TRAILER_SIZE:
            return False
        kid = trailer[0]
        key = self._keys.get(kid)
        if key is None:
            raise DecodeError("unknown_key", f"key id {kid} is not configured here")
        return hmac.compare_digest(bytes(trailer[1:]), mac_tag(key, kid, body))

    def __repr__(self) -> str:  # never the secrets
        return f"MacTrailer(key_ids={self.key_ids}, send_id={self.send_id})"


__all__ = [
    "CRC32",
    "MAC_KEY_SIZE",
    "MAC_TAG_SIZE",
    "Crc32Trailer",
    "MacTrailer",
    "Trailer",
    "mac_tag",
]
