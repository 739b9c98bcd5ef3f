"""UDP out of captured packets whatever the link layer (hrc.capture.demux): Ethernet and
VLANs, Linux cooked v1/v2, BSD null / OpenBSD loop in both byte orders, raw IP, IPv4
and IPv6 with extension headers; fragments skipped; whole, truncated and garbage
packets under hypothesis. The packets are built here, field by field, from the
formats' definitions, not with the code under test."""

from __future__ import annotations

import contextlib
import ipaddress
import struct
from collections.abc import Callable, Sequence

import pytest
from hypothesis import given
from hypothesis import strategies as st

from hrc.capture.demux import (
    PACKET_LINKTYPES,
    UdpDemux,
    endpoint,
    ip_udp,
    parse_udp6,
    udp_from_link,
)
from hrc.capture.ipv4 import UdpPacket, build_udp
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
)
from hrc.capture.record import CaptureRecord
from hrc.errors import CaptureError

V4 = UdpPacket("10.1.2.3", 40000, "10.1.2.4", 47700, b"HR\x01\x01payload")
V6 = UdpPacket("fe80::1", 40001, "2001:db8::7", 47700, b"HR\x01\x02v6 payload")


def ipv6(
    pkt: UdpPacket, ext: Sequence[tuple[int, bytes]] = (), payload_len: int | None = None
) -> bytes:
    """An IPv6 packet: ``ext`` = (header type, its bytes after next-header) in order."""
    udp = struct.pack("!HHHH", pkt.sport, pkt.dport, 8 + len(pkt.payload), 0) + pkt.payload
    chain = b""
    types = [t for t, _ in ext] + [17]
    for (_, body), nxt in zip(ext, types[1:], strict=True):
        chain += bytes([nxt]) + body
    plen = len(chain) + len(udp) if payload_len is None else payload_len
    head = struct.pack("!IHBB", 6 << 28, plen, types[0], 64)
    head += ipaddress.IPv6Address(pkt.src).packed + ipaddress.IPv6Address(pkt.dst).packed
    return head + chain + udp


def opts(n8: int) -> bytes:
    """Body (after next-header) of an 8*(n8+1)-byte options/routing header."""
    return bytes([n8]) + bytes(6 + 8 * n8)


def eth(ethertype: int, payload: bytes, vlans: tuple[int, ...] = ()) -> bytes:
    head = bytes.fromhex("020000000001") + bytes.fromhex("020000000002")
    for tpid in vlans:
        head += struct.pack("!HH", tpid, 0x0005)
    return head + struct.pack("!H", ethertype) + payload


def sll(proto: int, payload: bytes) -> bytes:
    # packet type, ARPHRD_LOOPBACK, address length 6, address (8, padded), protocol
    return struct.pack("!HHH8sH", 0, 772, 6, b"\0" * 8, proto) + payload


def sll2(proto: int, payload: bytes) -> bytes:
    # protocol, reserved, ifindex, ARPHRD, packet type, address length, address
    return struct.pack("!HHIHBB8s", proto, 0, 1, 772, 0, 6, b"\0" * 8) + payload


def v4() -> bytes:
    return build_udp(V4)


CASES = {
    "raw-101-v4": (LINKTYPE_RAW, v4(), V4),
    "raw-101-v6": (LINKTYPE_RAW, ipv6(V6), V6),
    "raw-12-v4": (LINKTYPE_RAW_DLT, v4(), V4),
    "ipv4-228": (LINKTYPE_IPV4, v4(), V4),
    "ipv6-229": (LINKTYPE_IPV6, ipv6(V6), V6),
    "ethernet-v4": (LINKTYPE_ETHERNET, eth(0x0800, v4()), V4),
    "ethernet-v6": (LINKTYPE_ETHERNET, eth(0x86DD, ipv6(V6)), V6),
    "ethernet-vlan": (LINKTYPE_ETHERNET, eth(0x0800, v4(), (0x8100,)), V4),
    "ethernet-qinq": (LINKTYPE_ETHERNET, eth(0x86DD, ipv6(V6), (0x88A8, 0x8100)), V6),
    "ethernet-padded": (LINKTYPE_ETHERNET, eth(0x0800, v4()) + b"\0" * 20 + b"FCS!", V4),
    "sll-v4": (LINKTYPE_LINUX_SLL, sll(0x0800, v4()), V4),
    "sll-v6": (LINKTYPE_LINUX_SLL, sll(0x86DD, ipv6(V6)), V6),
    "sll2-v4": (LINKTYPE_LINUX_SLL2, sll2(0x0800, v4()), V4),
    "sll2-v6": (LINKTYPE_LINUX_SLL2, sll2(0x86DD, ipv6(V6)), V6),
    "null-le-v4": (LINKTYPE_NULL, struct.pack("<I", 2) + v4(), V4),
    "null-be-v4": (LINKTYPE_NULL, struct.pack(">I", 2) + v4(), V4),
    "null-le-v6-macos": (LINKTYPE_NULL, struct.pack("<I", 30) + ipv6(V6), V6),
    "null-be-v6-freebsd": (LINKTYPE_NULL, struct.pack(">I", 28) + ipv6(V6), V6),
    "null-le-v6-linux": (LINKTYPE_NULL, struct.pack("<I", 10) + ipv6(V6), V6),
    "loop-be-v4": (LINKTYPE_LOOP, struct.pack(">I", 2) + v4(), V4),
    "loop-le-v6-openbsd": (LINKTYPE_LOOP, struct.pack("<I", 24) + ipv6(V6), V6),
    "v6-hop-dst-routing": (
        LINKTYPE_RAW,
        ipv6(V6, [(0, opts(0)), (60, opts(1)), (43, opts(0))]),
        V6,
    ),
    "v6-atomic-fragment": (LINKTYPE_RAW, ipv6(V6, [(44, b"\0\0\0\0\0\x12\x34")]), V6),
    "v6-ah": (LINKTYPE_RAW, ipv6(V6, [(51, bytes([2]) + bytes(14))]), V6),  # (2+2)*4 bytes
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_every_link_layer_yields_the_datagram(name: str) -> None:
    linktype, frame, want = CASES[name]
    assert udp_from_link(linktype, frame) == want


@pytest.mark.parametrize(
    ("linktype", "frame", "reason"),
    [
        (LINKTYPE_ETHERNET, eth(0x0806, b"\0" * 28), "not_ip"),  # ARP
        (LINKTYPE_ETHERNET, eth(0x0040, b"\xaa\xaa\x03" + b"\0" * 40), "not_ip"),  # 802.3 LLC
        (LINKTYPE_ETHERNET, b"\0" * 13, "truncated"),
        (LINKTYPE_ETHERNET, eth(0x0800, b"", (0x8100,))[:15], "truncated"),
        (LINKTYPE_LINUX_SLL, sll(0x0004, b"\0" * 20), "not_ip"),
        (LINKTYPE_LINUX_SLL2, b"\x08\x00" * 5, "truncated"),
        (LINKTYPE_NULL, struct.pack("<I", 7) + v4(), "not_ip"),
        (LINKTYPE_IPV6, v4(), "bad_ipv6"),  # v4 where v6 was declared
        (LINKTYPE_IPV4, ipv6(V6), "bad_ipv4"),
        (LINKTYPE_RAW, b"\x50" + b"\0" * 30, "not_ip"),
        (LINKTYPE_RAW, b"", "not_ip"),
        (LINKTYPE_RAW, v4()[:-3], "truncated"),  # a snaplen cut
        (LINKTYPE_RAW, ipv6(V6)[:-3], "truncated"),
        (LINKTYPE_RAW, ipv6(V6, payload_len=0), "bad_ipv6"),  # jumbogram
        (LINKTYPE_RAW, ipv6(V6, [(50, b"\0" * 15)]), "not_udp"),  # ESP
        (LINKTYPE_RAW, ipv6(V6, [(59, b"\0" * 7)]), "not_udp"),
        (LINKTYPE_RAW, struct.pack("!IHBB", 6 << 28, 20, 6, 64) + bytes(52), "not_udp"),  # TCP
        (LINKTYPE_USER0, b"\xff\x01\x02\x03\x04\x05", "other_linktype"),
        (147, v4(), "other_linktype"),
    ],
)
def test_what_carries_no_datagram_says_why(linktype: int, frame: bytes, reason: str) -> None:
    with pytest.raises(CaptureError) as info:
        udp_from_link(linktype, frame)
    assert info.value.reason == reason


def fragment_v4(offset8: int, more: bool) -> bytes:
    raw = bytearray(v4())
    raw[6:8] = struct.pack("!H", (0x2000 if more else 0) | offset8)
    return bytes(raw)


def fragment_v6(offset8: int, more: bool) -> bytes:
    return ipv6(V6, [(44, b"\0" + struct.pack("!HI", offset8 << 3 | more, 7))])


@pytest.mark.parametrize("make", [fragment_v4, fragment_v6], ids=["ipv4", "ipv6"])
@pytest.mark.parametrize(("offset8", "more"), [(0, True), (1, True), (185, False)])
def test_fragments_are_skipped_not_misparsed(
    make: Callable[[int, bool], bytes], offset8: int, more: bool
) -> None:
    frame = make(offset8, more)
    with pytest.raises(CaptureError) as info:
        ip_udp(frame)
    assert info.value.reason == "fragment"


def test_a_later_ipv4_fragment_too_short_for_a_udp_header_is_still_a_fragment() -> None:
    raw = bytearray(v4()[:24])  # 4 bytes of payload: no room for a UDP header
    raw[2:4] = struct.pack("!H", 24)
    raw[6:8] = struct.pack("!H", 100)
    with pytest.raises(CaptureError) as info:
        ip_udp(bytes(raw))
    assert info.value.reason == "fragment"


def test_the_demultiplexer_counts_per_link_type_and_reason() -> None:
    demux = UdpDemux()
    recs = [
        CaptureRecord(1, LINKTYPE_ETHERNET, eth(0x0800, v4())),
        CaptureRecord(2, LINKTYPE_ETHERNET, eth(0x0806, b"\0" * 28)),
        CaptureRecord(3, LINKTYPE_RAW, fragment_v4(1, False)),
        CaptureRecord(4, LINKTYPE_USER0, b"\xff" * 12),
        CaptureRecord(5, LINKTYPE_LINUX_SLL2, sll2(0x86DD, ipv6(V6))),
    ]
    got = [demux.feed(r) for r in recs]
    assert got == [V4, None, None, None, V6]
    st_ = demux.stats
    assert (st_.packets, st_.udp) == (5, 2)
    assert st_.skipped == {"not_ip": 1, "fragment": 1, "other_linktype": 1}
    text = st_.describe()
    assert text.startswith("5 packets read, link types ethernet 2, raw-ip 1, glove 1, linux-sll2 1")
    assert "skipped: fragment 1, not_ip 1" in text and "other_linktype" not in text


def test_endpoints_bracket_ipv6() -> None:
    assert endpoint("::1", 47700) == "[::1]:47700"
    assert endpoint("127.0.0.1", 1) == "127.0.0.1:1"


# ------------------------------------------------------------------ hypothesis

payloads = st.binary(max_size=300)
ports = st.integers(0, 65535)
v4addrs = st.integers(0, 2**32 - 1).map(lambda n: str(ipaddress.IPv4Address(n)))
v6addrs = st.integers(0, 2**128 - 1).map(lambda n: str(ipaddress.IPv6Address(n)))


@st.composite
def framed(draw: st.DrawFn) -> tuple[int, bytes, UdpPacket]:
    """A random datagram in a random IP version, extension chain and link layer."""
    six = draw(st.booleans())
    addrs = v6addrs if six else v4addrs
    pkt = UdpPacket(draw(addrs), draw(ports), draw(addrs), draw(ports), draw(payloads))
    if six:
        kinds = draw(st.lists(st.sampled_from([0, 43, 60, 44, 51]), max_size=4))
        ext = []
        for k in kinds:
            if k == 44:
                ext.append((k, b"\0" + struct.pack("!HI", 0, draw(st.integers(0, 2**32 - 1)))))
            elif k == 51:
                ext.append((k, bytes([1]) + bytes(10)))  # (1+2)*4 = 12 bytes
            else:
                ext.append((k, opts(draw(st.integers(0, 3)))))
        ip = ipv6(pkt, ext)
    else:
        ip = build_udp(pkt, ident=draw(st.integers(0, 0xFFFF)))
    ethertype = 0x86DD if six else 0x0800
    family = draw(st.sampled_from([10, 24, 28, 30])) if six else 2
    order = draw(st.sampled_from(["<I", ">I"]))
    vlans = tuple(draw(st.lists(st.sampled_from([0x8100, 0x88A8, 0x9100]), max_size=2)))
    choices = [
        (LINKTYPE_RAW, ip),
        (LINKTYPE_RAW_DLT, ip),
        (LINKTYPE_IPV6 if six else LINKTYPE_IPV4, ip),
        (LINKTYPE_ETHERNET, eth(ethertype, ip, vlans)),
        (LINKTYPE_LINUX_SLL, sll(ethertype, ip)),
        (LINKTYPE_LINUX_SLL2, sll2(ethertype, ip)),
        (LINKTYPE_NULL, struct.pack(order, family) + ip),
        (LINKTYPE_LOOP, struct.pack(order, family) + ip),
    ]
    linktype, frame = draw(st.sampled_from(choices))
    return linktype, frame, pkt


@given(framed())
def test_whole_packets_round_trip(case: tuple[int, bytes, UdpPacket]) -> None:
    linktype, frame, pkt = case
    assert udp_from_link(linktype, frame) == pkt


@given(framed(), st.data())
def test_truncated_packets_are_an_error_never_a_wrong_datagram(
    case: tuple[int, bytes, UdpPacket], data: st.DataObject
) -> None:
    linktype, frame, _ = case
    cut = data.draw(st.integers(0, len(frame) - 1))
    with pytest.raises(CaptureError):
        udp_from_link(linktype, frame[:cut])


@given(
    st.sampled_from(sorted(PACKET_LINKTYPES | {147, 148, 149, 2, 65535})), st.binary(max_size=200)
)
def test_garbage_raises_capture_error_only(linktype: int, frame: bytes) -> None:
    with contextlib.suppress(CaptureError):
        pkt = udp_from_link(linktype, frame)
        assert len(pkt.payload) <= len(frame)


@given(st.integers(0, 255), st.binary(max_size=120))
def test_ipv6_garbage_behind_a_valid_header(nxt: int, rest: bytes) -> None:
    head = struct.pack("!IHBB", 6 << 28, len(rest), nxt, 64) + bytes(32)
    with contextlib.suppress(CaptureError):
        pkt = parse_udp6(head + rest)
        assert len(pkt.payload) <= len(rest)
