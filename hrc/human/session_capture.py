"""One pcapng file per daemon session: glove reads, mocap frames, datagrams.

Three interfaces, one per stream (docs/captures.md): glove serial reads as
link type 147, mocap frames as 148 (msgpack body, hrc.mocap.record), and every
datagram sent or received as a real IPv4/UDP packet (101) so that Wireshark and
the dissector read it. Timestamps are wall-clock ns: the session's start time
advanced by the monotonic clock, so the streams stay on one clock.
"""

from __future__ import annotations

import logging
import os
import time

from hrc.capture import (
    LINKTYPE_RAW,
    LINKTYPE_USER0,
    LINKTYPE_USER1,
    CaptureRecord,
    PcapngWriter,
    format_for_path,
)
from hrc.capture.ipv4 import UdpPacket, build_udp
from hrc.capture.linktype import LINKTYPE_USER2

log = logging.getLogger("hrc.human")


#: The interfaces declared up front; sensors (149) are added on first use.
_DECLARED = (LINKTYPE_USER0, LINKTYPE_USER1, LINKTYPE_RAW)
#: Everything a session capture may record: classic pcap holds only one of them.
SESSION_LINKTYPES = (*_DECLARED, LINKTYPE_USER2)


def check_capture_path(path: str | os.PathLike[str]) -> str:
    """``path`` if a session capture can be written there in the format its name
    says (``.pcapng``; ``.pcap`` is refused: several link types); else
    ``ConfigError``, before anything starts."""
    format_for_path(path, SESSION_LINKTYPES)
    return os.fspath(path)


class SessionCapture:
    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = check_capture_path(path)
        self._epoch_ns = time.time_ns() - time.monotonic_ns()
        self._w = PcapngWriter(path, _DECLARED)
        self._ident = 0
        self.records = 0
        #: Why capturing stopped (disk full, device gone); "" while it works.
        self.failed = ""

    def wall_ns(self, mono_ns: int) -> int:
        return self._epoch_ns + mono_ns

    def glove_read(self, mono_ns: int, data: bytes) -> None:
        self._write(CaptureRecord(self.wall_ns(mono_ns), LINKTYPE_USER0, data))

    def mocap(self, mono_ns: int, body: bytes) -> None:
        self._write(CaptureRecord(self.wall_ns(mono_ns), LINKTYPE_USER1, body))

    def sensor(self, mono_ns: int, body: bytes) -> None:
        """An extra sensor's sample (link type 149, hrc.human.sensor_record); its
        interface is added on first use, so captures without sensors stay as before."""
        self._write(CaptureRecord(self.wall_ns(mono_ns), LINKTYPE_USER2, body))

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

    def _fail(self, exc: OSError) -> None:
        # A full disk must not take the daemon down: stop capturing, say so once.
        if not self.failed:
            self.failed = exc.strerror or str(exc)
            log.error("capture stopped (%s); the daemon keeps running", self.failed)

    def _write(self, rec: CaptureRecord) -> None:
        if self.failed:
            return
        try:
            self._w.write(rec)
        except OSError as exc:
            self._fail(exc)
            return
        self.records += 1

    def flush(self) -> None:
        if not self.failed:
            try:
                self._w.flush()
            except OSError as exc:
                self._fail(exc)

    def close(self) -> None:
        try:
            self._w.close()
        except OSError as exc:
            self._fail(exc)
