from __future__ import annotations

import contextlib
import socket
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from hrc.capture.ipv4 import UdpPacket, _checksum, build_udp, parse_udp
from hrc.errors import CaptureError

ports = st.integers(1, 65535)
addrs = st.tuples(*[st.integers(0, 255)] * 4).map(lambda t: ".".join(map(str, t)))


@given(addrs, ports, addrs, ports, st.binary(max_size=1500))
def test_round_trip(src: str, sport: int, dst: str, dport: int, payload: bytes) -> None:
    pkt = UdpPacket(src, sport, dst, dport, payload)
    raw = build_udp(pkt)
    assert parse_udp(raw) == pkt
    assert _checksum(raw[:20]) == 0  # the IPv4 header checksum verifies


def test_udp_checksum_matches_a_known_packet() -> None:
    raw = build_udp(UdpPacket("127.0.0.1", 40000, "127.0.0.1", 47700, b"HR"))
    src, dst = socket.inet_aton("127.0.0.1"), socket.inet_aton("127.0.0.1")
    udp = raw[20:]
    pseudo = src + dst + struct.pack("!BBH", 0, 17, len(udp))
    assert _checksum(pseudo + udp) == 0


@given(st.binary(max_size=80))
def test_garbage_raises_capture_error_only(blob: bytes) -> None:
    with contextlib.suppress(CaptureError):
        parse_udp(blob)


def test_not_udp() -> None:
    raw = bytearray(build_udp(UdpPacket("10.0.0.1", 1, "10.0.0.2", 2, b"x")))
    raw[9] = 6
    with pytest.raises(CaptureError, match="protocol 6"):
        parse_udp(bytes(raw))
