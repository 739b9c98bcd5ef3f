"""The thesis' glove decoder (Source Code 2, ``read_BT``), kept as a benchmark baseline.

It takes the bytes between the last two 0xFF of whatever was read: any pressure
of 255 or a lost byte silently yields a wrong frame, and it keeps only the newest
message of a read. Never use it for real input (FIELD-NOTES section 2).
"""

from __future__ import annotations

from hrc.glove.message import BURST_SIZE, HEADER, GloveFrame


class RfindBaseline:
    """``read_BT`` adapted to the framer interface: one frame per >= 12-byte read."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self.frames = 0

    def feed(self, data: bytes, t: float | None = None) -> list[GloveFrame]:
        self._buf += data
        if len(self._buf) < BURST_SIZE:
            return []
        buffer = self._buf
        self._buf = bytearray()
        idx = buffer[: buffer.rfind(HEADER)].rfind(HEADER)
        payload = buffer[idx + 1 : idx + 6]
        if len(payload) != 5:
            return []
        self.frames += 1
        p = payload
        return [GloveFrame((p[0], p[1], p[2], p[3], p[4]), t)]

    def flush(self) -> list[GloveFrame]:
        return []
