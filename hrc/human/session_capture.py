"""One pcapng file per daemon session: glove reads, mocap frames, datagrams.

Three interfaces, one per stream (docs/captures.md): glove serial reads as
link type 147, mocap frames as 148 (msgpack body, hrc.mocap.record), and every
datagram sent or received as a real IPv4/UDP packet (101) so that Wireshark and
the dissector read it. Timestamps are wall-clock ns: the session's start time
advanced by the monotonic clock, so the streams stay on one clock.
"""

from __future__ import annotations

import os
import time

from hrc.capture import LINKTYPE_RAW, LINKTYPE_USER0, LINKTYPE_USER1, CaptureRecord, PcapngWriter
from hrc.capture.ipv4 import UdpPacket, build_udp


class SessionCapture:
    def __init__(self, path: str | os.PathLike[str]) -> None:
        self._epoch_ns = time.time_ns() - time.monotonic_ns()
        self._w = PcapngWriter(path, (LINKTYPE_USER0, LINKTYPE_USER1, LINKTYPE_RAW))
        self._ident = 0
        self.records = 0

    def wall_ns(self, mono_ns: int) -> int:
        return self._epoch_ns + mono_ns

    def glove_read(self, mono_ns: int, data: bytes) -> None:
        self._write(CaptureRecord(self.wall_ns(mono_ns), LINKTYPE_USER0, data))

    def mocap(self, mono_ns: int, body: bytes) -> None:
        self._write(CaptureRecord(self.wall_ns(mono_ns), LINKTYPE_USER1, body))

    def datagram(
        self, mono_ns: int, src: tuple[str, int], dst: tuple[str, int], payload: bytes
    ) -> None:
        self._ident = (self._ident + 1) & 0xFFFF
        try:
            packet = build_udp(
                UdpPacket(src[0], src[1], dst[0], dst[1], payload), ident=self._ident
            )
        except ValueError:
            return  # an IPv6 peer: not representable as LINKTYPE_RAW IPv4
        self._write(CaptureRecord(self.wall_ns(mono_ns), LINKTYPE_RAW, packet))

    def _write(self, rec: CaptureRecord) -> None:
        self._w.write(rec)
        self.records += 1

    def flush(self) -> None:
        self._w.flush()

    def close(self) -> None:
        self._w.close()
