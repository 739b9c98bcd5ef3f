"""Decoding for observers: capture tools, listeners and the daemons' taps.

A receiver checks one trailer kind and drops everything else. An observer
(``hrc-robot decode-udp``, ``listen``, ``capture-to-mcap``, the frame replayer,
a tap) must instead show whatever the capture holds: a CRC-32 datagram is
checked (anyone can compute a CRC), a MAC datagram is verified when the tool
has the key, and otherwise decoded WITHOUT verifying -- its body is clear text
(SPEC.md 4.2) -- and labelled ``unverified``, never silently skipped.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Final

from hrc.errors import DecodeError
from hrc.wire.constants import TRAILER_SIZE, Kind, TrailerKind
from hrc.wire.control import ControlDatagram, decode_control
from hrc.wire.frame import FrameDatagram, decode_frame
from hrc.wire.trailer import CRC32, Trailer

_OFF_TRAILER_KIND: Final[int] = 5


class Check(enum.StrEnum):
    """What an observer established about a datagram's trailer."""

    CRC32 = "crc32"  # CRC-32 right: not corrupted (says nothing about the sender)
    MAC = "mac"  # MAC verified with a key this tool holds: authentic
    UNVERIFIED = "unverified"  # MAC trailer, no key here: decoded, not verified


class _AcceptAnyTrailer:
    """A trailer of ``kind`` whose bytes are not checked: observers only.

    Private on purpose: a receive path must never get hold of one, so it can
    only be used through ``decode_observed`` below, which labels the result.
    """

    def __init__(self, kind: TrailerKind) -> None:
        self.kind = kind

    def seal(self, body: bytes) -> bytes:
        raise TypeError("an unverified trailer cannot seal")

    def verify(self, body: bytes | memoryview, trailer: bytes | memoryview) -> bool:
        return len(trailer) == TRAILER_SIZE


_UNVERIFIED_MAC: Final = _AcceptAnyTrailer(TrailerKind.MAC)


@dataclass(frozen=True, slots=True)
class Observed:
    """A decoded datagram and how far its trailer was checked."""

    datagram: FrameDatagram | ControlDatagram
    check: Check

    @property
    def verified(self) -> bool:
        """Whether the trailer was checked (CRC-32 right, or MAC verified)."""
        return self.check is not Check.UNVERIFIED


def _decode(data: bytes | memoryview, trailer: Trailer) -> FrameDatagram | ControlDatagram:
    if len(data) < 4:
        raise DecodeError("short", f"{len(data)} bytes")
    if data[3] == Kind.FRAME:
        return decode_frame(data, trailer)
    if data[3] == Kind.CONTROL:
        return decode_control(data, trailer)
    if data[0:2] != b"HR":
        raise DecodeError("bad_magic", f"magic {bytes(data[0:2])!r}")
    raise DecodeError("bad_kind", f"kind {data[3]}")


def decode_observed(data: bytes | memoryview, key: Trailer | None = None) -> Observed:
    """Decode a datagram of either trailer kind; every defect raises ``DecodeError``.

    ``key`` (a ``MacTrailer``) verifies MAC datagrams: a wrong tag is
    ``bad_trailer``, an id it lacks ``unknown_key``. Without it, a MAC
    datagram's body is decoded and the result says ``unverified``.
    """
    kind = data[_OFF_TRAILER_KIND] if len(data) > _OFF_TRAILER_KIND else TrailerKind.CRC32
    if kind == TrailerKind.MAC:
        if key is not None and key.kind == TrailerKind.MAC:
            return Observed(_decode(data, key), Check.MAC)
        return Observed(_decode(data, _UNVERIFIED_MAC), Check.UNVERIFIED)
    # CRC-32, or an unknown kind: the CRC decoder reports bad_trailer_kind for the latter.
    return Observed(_decode(data, CRC32), Check.CRC32)


def decode_body(data: bytes | memoryview) -> FrameDatagram | ControlDatagram:
    """A datagram a daemon already verified (its taps): decoded, trailer not re-checked."""
    return decode_observed(data).datagram


__all__ = ["Check", "Observed", "decode_body", "decode_observed"]
