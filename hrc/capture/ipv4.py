"""IPv4/UDP packets for LINKTYPE_RAW capture records (other link layers and IPv6:
hrc.capture.demux).

Datagrams are captured as real IPv4/UDP packets so that Wireshark and tshark
decode them on our port with the dissector in protocol/wireshark/.
"""

from __future__ import annotations

import ipaddress
import struct
from dataclasses import dataclass
from typing import Final

from hrc.errors import CaptureError

_IP: Final = struct.Struct("!BBHHHBBH4s4s")
_UDP: Final = struct.Struct("!HHHH")
_PROTO_UDP: Final = 17


@dataclass(frozen=True, slots=True)
class UdpPacket:
    src: str
    sport: int
    dst: str
    dport: int
    payload: bytes


def _checksum(data: bytes) -> int:
    if len(data) % 2:
        data += b"\x00"
    total: int = sum(struct.unpack(f"!{len(data) // 2}H", data))
    while total >> 16:
        total = (total & 0xFFFF) + (total >> 16)
    return ~total & 0xFFFF


def build_udp(pkt: UdpPacket, *, ident: int = 0, ttl: int = 64) -> bytes:
    """An IPv4 packet (no options, DF set) carrying ``pkt`` with valid checksums."""
    src = ipaddress.IPv4Address(pkt.src).packed
    dst = ipaddress.IPv4Address(pkt.dst).packed
    udp_len = _UDP.size + len(pkt.payload)
    if udp_len > 0xFFFF - _IP.size:
        raise ValueError("UDP payload too large for IPv4")
    pseudo = src + dst + struct.pack("!BBH", 0, _PROTO_UDP, udp_len)
    udp_head = _UDP.pack(pkt.sport, pkt.dport, udp_len, 0)
    csum = _checksum(pseudo + udp_head + pkt.payload) or 0xFFFF
    udp = _UDP.pack(pkt.sport, pkt.dport, udp_len, csum) + pkt.payload
    total = _IP.size + len(udp)
    head = _IP.pack(0x45, 0, total, ident & 0xFFFF, 0x4000, ttl, _PROTO_UDP, 0, src, dst)
    head = head[:10] + struct.pack("!H", _checksum(head)) + head[12:]
    return head + udp


def parse_udp(packet: bytes) -> UdpPacket:
    """The UDP datagram in an IPv4 packet; ``CaptureError`` for anything else."""
    if len(packet) < _IP.size:
        raise CaptureError("bad_ipv4", f"{len(packet)} bytes is shorter than an IPv4 header")
    vihl, _tos, total, _id, frag, _ttl, proto, _csum, src, dst = _IP.unpack_from(packet)
    if vihl >> 4 != 4:
        raise CaptureError("bad_ipv4", f"IP version {vihl >> 4}")
    ihl = (vihl & 0x0F) * 4
    if ihl < _IP.size or total < ihl:
        raise CaptureError("bad_ipv4", "inconsistent IPv4 lengths")
    if total > len(packet):
        # The capture kept fewer bytes than the packet had (snaplen, a cut file).
        raise CaptureError("truncated", f"IPv4 packet of {total} bytes, {len(packet)} captured")
    if proto != _PROTO_UDP:
        raise CaptureError("not_udp", f"IP protocol {proto}")
    # Checked before the UDP header: a later fragment has none, the first an incomplete one.
    if frag & 0x3FFF:
        raise CaptureError("fragment", "IPv4 fragments are not reassembled")
    if total < ihl + _UDP.size:
        raise CaptureError("bad_udp", "shorter than a UDP header")
    sport, dport, ulen, _ = _UDP.unpack_from(packet, ihl)
    if ulen < _UDP.size or ihl + ulen > total:
        raise CaptureError("bad_udp", "inconsistent UDP length")
    payload = packet[ihl + _UDP.size : ihl + ulen]
    return UdpPacket(
        str(ipaddress.IPv4Address(src)),
        sport,
        str(ipaddress.IPv4Address(dst)),
        dport,
        bytes(payload),
    )
