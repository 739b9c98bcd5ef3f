"""UDP datagrams out of captured packets, whatever wrote the capture (sans-IO).

hrc's own captures store IPv4 packets (link type 101); a user's own capture is
usually Ethernet (``tshark -i lo``), Linux cooked (``-i any``) or BSD loopback.
Every tool that reads UDP from a capture (``decode-udp``, the FRAME replayer,
``capture-to-mcap``) goes through ``udp_from_link`` / ``UdpDemux`` here, so
they all read the same link layers:

* Ethernet II (1), with 802.1Q / 802.1ad VLAN tags;
* Linux cooked v1 (113) and v2 (276);
* BSD null (0) and OpenBSD loop (108), the family field in either byte order;
* raw IP (101 and 12: IPv4 or IPv6 by version; 228 IPv4 only; 229 IPv6 only).

IPv4 and IPv6 are both read; IPv6 extension headers (hop-by-hop, routing,
destination options, mobility, HIP, shim6, AH, an atomic fragment header) are
skipped. Fragments are not reassembled: they are skipped and counted, never
mis-parsed as a datagram. Every record that carries no UDP datagram raises
``CaptureError`` with a short reason (``UdpDemux`` counts them per reason).
"""

from __future__ import annotations

import ipaddress
import struct
from collections import Counter
from dataclasses import dataclass, field
from typing import Final

from hrc.capture.ipv4 import UdpPacket, parse_udp
from hrc.capture.linktype import (
    LINKTYPE_ETHERNET,
    LINKTYPE_IPV4,
    LINKTYPE_IPV6,
    LINKTYPE_LINUX_SLL,
    LINKTYPE_LINUX_SLL2,
    LINKTYPE_LOOP,
    LINKTYPE_NULL,
    LINKTYPE_RAW,
    LINKTYPE_RAW_DLT,
    LINKTYPE_USER0,
    LINKTYPE_USER1,
    LINKTYPE_USER2,
)
from hrc.capture.record import CaptureRecord
from hrc.errors import CaptureError

ETHERTYPE_IPV4: Final[int] = 0x0800
ETHERTYPE_IPV6: Final[int] = 0x86DD
#: 802.1Q, 802.1ad (QinQ outer) and the pre-standard QinQ tag.
ETHERTYPE_VLAN: Final[frozenset[int]] = frozenset({0x8100, 0x88A8, 0x9100})
_MAX_VLAN_TAGS: Final = 4
_ETH_HEADER: Final = 14
_SLL_HEADER: Final = 16
_SLL2_HEADER: Final = 20
_NULL_HEADER: Final = 4
#: AF_INET everywhere; AF_INET6 is 10 on Linux, 24 on NetBSD/OpenBSD, 28 FreeBSD, 30 macOS.
_AF_INET: Final[frozenset[int]] = frozenset({2})
_AF_INET6: Final[frozenset[int]] = frozenset({10, 24, 28, 30})

_IP6: Final = struct.Struct("!IHBB16s16s")
_UDP: Final = struct.Struct("!HHHH")
_PROTO_UDP: Final = 17
_IP6_FRAGMENT: Final = 44
_IP6_AH: Final = 51
_IP6_ESP: Final = 50
_IP6_NO_NEXT: Final = 59
#: Extension headers whose length byte counts 8-octet units beyond the first 8.
_IP6_EXT_8: Final[frozenset[int]] = frozenset({0, 43, 60, 135, 139, 140})
_MAX_IP6_EXT: Final = 16

#: Short names of link types, for summaries.
LINKTYPE_NAMES: Final[dict[int, str]] = {
    LINKTYPE_NULL: "null",
    LINKTYPE_ETHERNET: "ethernet",
    LINKTYPE_RAW_DLT: "raw-ip",
    LINKTYPE_RAW: "raw-ip",
    LINKTYPE_LOOP: "loop",
    LINKTYPE_LINUX_SLL: "linux-sll",
    LINKTYPE_LINUX_SLL2: "linux-sll2",
    LINKTYPE_IPV4: "ipv4",
    LINKTYPE_IPV6: "ipv6",
    LINKTYPE_USER0: "glove",
    LINKTYPE_USER1: "mocap",
    LINKTYPE_USER2: "sensor",
}
#: The link types ``udp_from_link`` reads.
PACKET_LINKTYPES: Final[frozenset[int]] = frozenset(
    {
        LINKTYPE_NULL,
        LINKTYPE_ETHERNET,
        LINKTYPE_RAW_DLT,
        LINKTYPE_RAW,
        LINKTYPE_LOOP,
        LINKTYPE_LINUX_SLL,
        LINKTYPE_LINUX_SLL2,
        LINKTYPE_IPV4,
        LINKTYPE_IPV6,
    }
)


def linktype_name(linktype: int) -> str:
    return LINKTYPE_NAMES.get(linktype, str(linktype))


def endpoint(host: str, port: int) -> str:
    """``host:port``, with an IPv6 address in brackets (``[::1]:47700``)."""
    return f"[{host}]:{port}" if ":" in host else f"{host}:{port}"


# -- IP --------------------------------------------------------------------------


def parse_udp6(packet: bytes) -> UdpPacket:
    """The UDP datagram in an IPv6 packet (extension headers skipped)."""
    if len(packet) < _IP6.size:
        raise CaptureError("bad_ipv6", f"{len(packet)} bytes is shorter than an IPv6 header")
    vtcfl, plen, nxt, _hops, src, dst = _IP6.unpack_from(packet)
    if vtcfl >> 28 != 6:
        raise CaptureError("bad_ipv6", f"IP version {vtcfl >> 28}")
    if plen == 0:
        raise CaptureError("bad_ipv6", "jumbograms (payload length 0) are not read")
    end = _IP6.size + plen
    if end > len(packet):
        raise CaptureError("truncated", f"IPv6 packet of {end} bytes, {len(packet)} captured")
    off = _IP6.size
    for _ in range(_MAX_IP6_EXT):
        if nxt == _PROTO_UDP:
            break
        if off + 8 > end:
            raise CaptureError("bad_ipv6", f"extension header {nxt} runs past the packet")
        if nxt in _IP6_EXT_8:
            nxt, size = packet[off], (packet[off + 1] + 1) * 8
        elif nxt == _IP6_AH:
            nxt, size = packet[off], (packet[off + 1] + 2) * 4
        elif nxt == _IP6_FRAGMENT:
            (frag,) = struct.unpack_from("!H", packet, off + 2)
            if frag & 0xFFF9:  # an offset or "more fragments": a piece of a datagram
                raise CaptureError("fragment", "IPv6 fragments are not reassembled")
            nxt, size = packet[off], 8  # an atomic fragment: the whole datagram
        elif nxt == _IP6_ESP:
            raise CaptureError("not_udp", "IPv6 ESP (encrypted payload)")
        elif nxt == _IP6_NO_NEXT:
            raise CaptureError("not_udp", "IPv6 packet without payload")
        else:
            raise CaptureError("not_udp", f"IPv6 next header {nxt}")
        off += size
    else:
        raise CaptureError("bad_ipv6", f"more than {_MAX_IP6_EXT} extension headers")
    if off + _UDP.size > end:
        raise CaptureError("bad_udp", "shorter than a UDP header")
    sport, dport, ulen, _ = _UDP.unpack_from(packet, off)
    if ulen < _UDP.size or off + ulen > end:
        raise CaptureError("bad_udp", "inconsistent UDP length")
    return UdpPacket(
        str(ipaddress.IPv6Address(src)),
        sport,
        str(ipaddress.IPv6Address(dst)),
        dport,
        bytes(packet[off + _UDP.size : off + ulen]),
    )


def ip_udp(packet: bytes, version: int | None = None) -> UdpPacket:
    """The UDP datagram in an IP packet; ``version`` 4 or 6 if the link layer said so."""
    if not packet:
        raise CaptureError("not_ip", "empty packet")
    v = packet[0] >> 4
    if version is not None and v != version:
        raise CaptureError(f"bad_ipv{version}", f"IP version {v} where IPv{version} was declared")
    if v == 4:
        return parse_udp(packet)
    if v == 6:
        return parse_udp6(packet)
    raise CaptureError("not_ip", f"IP version {v}")


# -- link layers -------------------------------------------------------------------


def _by_ethertype(ethertype: int, frame: bytes, off: int) -> UdpPacket:
    # VLAN tags: 2 bytes TCI, then the next ethertype (bounded: a loop of tags is garbage).
    for _ in range(_MAX_VLAN_TAGS):
        if ethertype not in ETHERTYPE_VLAN:
            break
        if len(frame) < off + 4:
            raise CaptureError("truncated", "VLAN tag cut short")
        (ethertype,) = struct.unpack_from("!H", frame, off + 2)
        off += 4
    if ethertype == ETHERTYPE_IPV4:
        return ip_udp(frame[off:], 4)
    if ethertype == ETHERTYPE_IPV6:
        return ip_udp(frame[off:], 6)
    if ethertype < 0x0600:
        raise CaptureError("not_ip", "IEEE 802.3 frame (LLC), not IP")
    raise CaptureError("not_ip", f"ethertype 0x{ethertype:04x}")


def _need(frame: bytes, size: int, what: str) -> None:
    if len(frame) < size:
        raise CaptureError("truncated", f"{len(frame)} bytes, shorter than a {what} header")


def udp_from_link(linktype: int, frame: bytes) -> UdpPacket:
    """The UDP datagram in one captured packet of ``linktype``; ``CaptureError`` if none."""
    if linktype == LINKTYPE_ETHERNET:
        _need(frame, _ETH_HEADER, "Ethernet")
        (ethertype,) = struct.unpack_from("!H", frame, 12)
        return _by_ethertype(ethertype, frame, _ETH_HEADER)
    if linktype == LINKTYPE_LINUX_SLL:
        _need(frame, _SLL_HEADER, "Linux cooked")
        (proto,) = struct.unpack_from("!H", frame, 14)
        return _by_ethertype(proto, frame, _SLL_HEADER)
    if linktype == LINKTYPE_LINUX_SLL2:
        _need(frame, _SLL2_HEADER, "Linux cooked v2")
        (proto,) = struct.unpack_from("!H", frame, 0)
        return _by_ethertype(proto, frame, _SLL2_HEADER)
    if linktype in (LINKTYPE_NULL, LINKTYPE_LOOP):
        _need(frame, _NULL_HEADER, "loopback")
        # Written in the capturing host's byte order (NULL) or big-endian (LOOP), and
        # files travel between hosts: accept either order.
        families = {int.from_bytes(frame[:4], "little"), int.from_bytes(frame[:4], "big")}
        if families & _AF_INET:
            return ip_udp(frame[_NULL_HEADER:], 4)
        if families & _AF_INET6:
            return ip_udp(frame[_NULL_HEADER:], 6)
        raise CaptureError("not_ip", f"address family 0x{frame[:4].hex()}")
    if linktype in (LINKTYPE_RAW, LINKTYPE_RAW_DLT):
        return ip_udp(frame)
    if linktype == LINKTYPE_IPV4:
        return ip_udp(frame, 4)
    if linktype == LINKTYPE_IPV6:
        return ip_udp(frame, 6)
    raise CaptureError("other_linktype", f"link type {linktype_name(linktype)} carries no packets")


# -- counting over a whole capture -------------------------------------------------


@dataclass
class DemuxStats:
    """What a capture held: records per link type, UDP datagrams, the rest per reason."""

    packets: int = 0
    udp: int = 0
    linktypes: Counter[int] = field(default_factory=Counter)
    skipped: Counter[str] = field(default_factory=Counter)

    def describe(self) -> str:
        """``N packets read, link types ethernet 12, glove 3; skipped: not_udp 4``."""
        kinds = ", ".join(f"{linktype_name(k)} {v}" for k, v in sorted(self.linktypes.items()))
        text = f"{self.packets} packets read, link types {kinds or 'none'}"
        skipped = {k: v for k, v in self.skipped.items() if k != "other_linktype"}
        if skipped:
            text += "; skipped: " + ", ".join(f"{k} {v}" for k, v in sorted(skipped.items()))
        return text


class UdpDemux:
    """``udp_from_link`` over a stream of records, counting what carried no datagram."""

    def __init__(self) -> None:
        self.stats = DemuxStats()

    def feed(self, record: CaptureRecord) -> UdpPacket | None:
        st = self.stats
        st.packets += 1
        st.linktypes[record.linktype] += 1
        try:
            pkt = udp_from_link(record.linktype, record.data)
        except CaptureError as exc:
            st.skipped[exc.reason] += 1
            return None
        st.udp += 1
        return pkt


__all__ = [
    "PACKET_LINKTYPES",
    "DemuxStats",
    "UdpDemux",
    "endpoint",
    "ip_udp",
    "linktype_name",
    "parse_udp6",
    "udp_from_link",
]
