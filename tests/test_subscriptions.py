"""hrc.human.subscriptions: leases on a fake clock, allowlist, caps, every CONTROL message."""

from __future__ import annotations

from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from hrc.human.subscriptions import SubscriberTable, allowed, parse_allowlist
from hrc.wire import (
    ControlDatagram,
    FrameDatagram,
    Hello,
    Ping,
    Pong,
    Status,
    StatusRequest,
    Stop,
    Subscribe,
    Unsubscribe,
    decode_datagram,
    encode_control,
    encode_frame,
)

SESSION = 0xC0FFEE
ROBOT = ("127.0.0.1", 40001)
OTHER = ("127.0.0.1", 40002)
MS = 1_000_000
S = 1_000_000_000


def hello(lease_ms: int) -> Hello:
    return Hello(
        software="hrc test",
        markers=("thumb", "index", "middle", "ring", "pinky"),
        lease_ms=lease_ms,
    )


def make_table(
    *,
    allow: tuple[str, ...] = ("127.0.0.1/32",),
    lease_s: float = 3.0,
    max_subscribers: int = 8,
    counters: dict[str, int | float | str | bool] | None = None,
) -> SubscriberTable:
    return SubscriberTable(
        SESSION,
        allow=allow,
        lease_s=lease_s,
        max_subscribers=max_subscribers,
        hello=hello,
        status=lambda: Status(
            uptime_s=12.5, counters=counters if counters is not None else {"x": 1}
        ),
    )


class Robot:
    """Builds CONTROL datagrams with its own session and sequence."""

    def __init__(self, session: int = 0x5EB5) -> None:
        self.session = session
        self.seq = 0

    def __call__(self, msg: Any) -> bytes:
        self.seq += 1
        return encode_control(ControlDatagram(self.session, self.seq, msg))


def replies(
    table: SubscriberTable, data: bytes, addr: tuple[str, int] = ROBOT, t: int = 0
) -> list[Any]:
    out = table.handle(data, addr, now_ns=t, recv_ns=t)
    decoded = []
    for reply, peer in out:
        assert peer == addr  # every reply goes back to the sender
        d = decode_datagram(reply)
        assert isinstance(d, ControlDatagram)
        assert d.session_id == SESSION
        decoded.append(d)
    return decoded


# -- leases --------------------------------------------------------------------


def test_subscribe_replies_hello_with_the_grant_and_adds_a_target() -> None:
    t = make_table()
    r = Robot()
    [d] = replies(t, r(Subscribe(lease_ms=2000, name="arm")))
    assert d.message == hello(2000)
    assert t.targets(0) == [ROBOT]
    [sub] = t.subscribers
    assert (sub.name, sub.session_id, sub.lease_ms, sub.expires_ns) == ("arm", 0x5EB5, 2000, 2 * S)
    assert t.counters["subscribed"] == 1 and t.counters["subscribers"] == 1


def test_lease_is_capped_by_the_config() -> None:
    t = make_table(lease_s=3.0)
    [d] = replies(t, Robot()(Subscribe(lease_ms=3_600_000)))
    assert d.message.lease_ms == 3000
    assert t.targets(3 * S - 1) == [ROBOT]
    assert t.targets(3 * S) == []
    assert t.counters["expired"] == 1


def test_lease_runs_from_receipt() -> None:
    t = make_table()
    t.handle(Robot()(Subscribe(lease_ms=1000)), ROBOT, now_ns=5 * S, recv_ns=4 * S)
    assert t.targets(5 * S - 1) == [ROBOT]
    assert t.targets(5 * S) == []


def test_renewal_extends_the_lease() -> None:
    t = make_table()
    r = Robot()
    replies(t, r(Subscribe(lease_ms=1000)), t=0)
    for k in range(1, 10):  # renew every half lease, as the spec recommends
        replies(t, r(Subscribe(lease_ms=1000)), t=k * 500 * MS)
        assert t.targets(k * 500 * MS + 999 * MS) == [ROBOT]
    assert t.counters["renewed"] == 9
    assert t.counters["subscribed"] == 1
    assert t.subscribers[0].since_ns == 0
    assert t.targets(20 * S) == []


def test_lapsed_lease_then_subscribe_is_a_new_subscription() -> None:
    t = make_table()
    r = Robot()
    replies(t, r(Subscribe(lease_ms=1000)), t=0)
    replies(t, r(Subscribe(lease_ms=1000)), t=2 * S)
    assert t.counters["subscribed"] == 2
    assert t.counters["expired"] == 1
    assert "renewed" not in t.counters
    assert t.subscribers[0].since_ns == 2 * S


def test_zero_lease_ends_the_subscription() -> None:
    t = make_table()
    r = Robot()
    replies(t, r(Subscribe(lease_ms=1000)))
    [d] = replies(t, r(Subscribe(lease_ms=0)))
    assert d.message.lease_ms == 0
    assert t.targets(0) == []
    assert t.counters["unsubscribed"] == 1


@pytest.mark.parametrize("msg", [Unsubscribe(), Stop(reason="robot going away")])
def test_unsubscribe_and_stop_remove_without_reply(msg: Any) -> None:
    t = make_table()
    r = Robot()
    replies(t, r(Subscribe(lease_ms=1000)))
    replies(t, r(Subscribe(lease_ms=1000)), addr=OTHER)
    assert replies(t, r(msg)) == []
    assert t.targets(0) == [OTHER]
    assert t.counters["unsubscribed"] == 1
    assert replies(t, r(msg)) == []  # again: nothing left to remove
    assert t.counters["unsubscribed"] == 1


def test_subscribers_are_keyed_by_address_and_port() -> None:
    t = make_table()
    r = Robot()
    for port in (1, 2, 3):
        replies(t, r(Subscribe(lease_ms=1000)), addr=("127.0.0.1", port))
    assert sorted(t.targets(0)) == [("127.0.0.1", 1), ("127.0.0.1", 2), ("127.0.0.1", 3)]


def test_cap_refuses_the_extra_subscriber() -> None:
    t = make_table(max_subscribers=2)
    r = Robot()
    replies(t, r(Subscribe(lease_ms=1000)), addr=("127.0.0.1", 1))
    replies(t, r(Subscribe(lease_ms=1000)), addr=("127.0.0.1", 2))
    [d] = replies(t, r(Subscribe(lease_ms=1000)), addr=("127.0.0.1", 3))
    assert d.message.lease_ms == 0  # refused: a zero grant
    assert len(t.targets(0)) == 2
    assert t.counters["refused_full"] == 1
    # A subscriber already in the table still renews.
    [d] = replies(t, r(Subscribe(lease_ms=1000)), addr=("127.0.0.1", 2))
    assert d.message.lease_ms == 1000
    # Once a lease lapses there is room again.
    replies(t, r(Subscribe(lease_ms=500)), addr=("127.0.0.1", 1), t=0)
    [d] = replies(t, r(Subscribe(lease_ms=1000)), addr=("127.0.0.1", 3), t=600 * MS)
    assert d.message.lease_ms == 1000


# -- allowlist -------------------------------------------------------------------


def test_disallowed_addresses_are_dropped_unanswered() -> None:
    t = make_table(allow=("10.1.0.0/16", "192.168.5.7"))
    r = Robot()
    assert replies(t, r(Subscribe(lease_ms=1000)), addr=("10.2.0.1", 5)) == []
    assert replies(t, r(Ping(id=1, t1_ns=1)), addr=("192.168.5.8", 5)) == []
    assert replies(t, b"garbage", addr=("8.8.8.8", 5)) == []
    assert t.counters["rx_denied"] == 3
    assert not any(k.startswith("rx_bad") for k in t.counters)  # not even decoded
    assert t.targets(0) == []
    assert len(replies(t, r(Subscribe(lease_ms=1000)), addr=("10.1.255.254", 5))) == 1
    assert len(replies(t, r(Subscribe(lease_ms=1000)), addr=("192.168.5.7", 5))) == 1
    assert len(t.targets(0)) == 2


def test_allowlist_matching() -> None:
    nets = parse_allowlist(["127.0.0.1/32", "10.0.0.0/8", "fd00::/8", "::1"])
    assert allowed("127.0.0.1", nets)
    assert not allowed("127.0.0.2", nets)
    assert allowed("10.200.3.4", nets)
    assert allowed("fd12::1", nets)
    assert allowed("::1", nets)
    assert allowed("::ffff:10.0.0.1", nets)  # an IPv4 peer on a dual-stack socket
    assert not allowed("::ffff:11.0.0.1", nets)
    assert not allowed("fe80::1%eth0", nets)
    assert not allowed("not an address", nets)
    assert not allowed("", nets)


def test_parse_allowlist_rejects_bad_entries() -> None:
    with pytest.raises(ValueError, match=r"'10\.0\.0\.1/8' is not an IP address or CIDR"):
        parse_allowlist(["10.0.0.1/8"])
    with pytest.raises(ValueError, match="'nope'"):
        parse_allowlist(["nope"])


# -- the other messages ------------------------------------------------------------


def test_ping_gets_a_pong_with_receipt_and_reply_times() -> None:
    t = make_table()
    out = t.handle(Robot()(Ping(id=7, t1_ns=123)), ROBOT, now_ns=5000, recv_ns=4000)
    [(data, peer)] = out
    d = decode_datagram(data)
    assert isinstance(d, ControlDatagram)
    assert peer == ROBOT
    assert d.message == Pong(id=7, t1_ns=123, t2_ns=4000, t3_ns=5000)
    assert t.targets(0) == []  # a ping subscribes nobody


def test_status_request_gets_status() -> None:
    t = make_table(counters={"frames": 10, "rate_hz": 86.9, "mode": "sim", "ok": True})
    [d] = replies(t, Robot()(StatusRequest()))
    assert d.message == Status(
        uptime_s=12.5, counters={"frames": 10, "rate_hz": 86.9, "mode": "sim", "ok": True}
    )


def test_oversized_status_is_split_into_parts() -> None:
    many = {f"counter_number_{i:03d}": i for i in range(200)}
    t = make_table(counters=many)
    [d] = replies(t, Robot()(StatusRequest()))
    counters = d.message.counters
    kept = len(counters) - 1
    assert 0 < kept < 64
    assert counters["counters_omitted"] == 200 - kept
    # Part 1 of several (tests/test_status_parts.py): the zero is ranked last.
    assert d.message.part == 1 and d.message.parts > 1 and d.message.total == 200
    assert all(counters[f"counter_number_{i:03d}"] == i for i in range(1, kept + 1))
    assert t.counters["status_split"] == 1


def test_unencodable_reply_is_counted_not_sent() -> None:
    t = make_table(counters={"bad": "x" * 300})  # a str over the 256-byte limit
    [d] = replies(t, Robot()(StatusRequest()))
    assert d.message.counters == {"counters_omitted": 1}
    t2 = SubscriberTable(
        SESSION,
        allow=["127.0.0.1"],
        lease_s=1,
        max_subscribers=1,
        hello=hello,
        status=lambda: Status(uptime_s=float("nan")),
    )
    assert replies(t2, Robot()(StatusRequest())) == []
    assert t2.counters["tx_invalid_status"] == 1


@pytest.mark.parametrize(
    "msg",
    [hello(1000), Pong(id=1, t1_ns=1, t2_ns=2, t3_ns=3), Status(uptime_s=1.0)],
)
def test_replies_from_peers_are_counted_and_ignored(msg: Any) -> None:
    t = make_table()
    assert replies(t, Robot()(msg)) == []
    assert t.counters[f"rx_unexpected_{msg.TYPE}"] == 1


def test_frames_are_dropped_and_counted() -> None:
    frame = FrameDatagram(
        session_id=1,
        seq=1,
        t_send_ns=1,
        t_glove_ns=1,
        t_mocap_ns=0,
        mocap_frame=0,
        glove_counter=1,
        pressures=(1, 2, 3, 4, 5),
    )
    t = make_table()
    assert replies(t, encode_frame(frame)) == []
    assert t.counters["rx_frame"] == 1


@pytest.mark.parametrize(
    ("data", "reason"),
    [(b"HR", "short"), (b"XX\x01\x02" + bytes(30), "bad_magic"), (b"HR\x01\x09", "bad_kind")],
)
def test_decode_errors_are_counted_by_reason(data: bytes, reason: str) -> None:
    t = make_table()
    assert replies(t, data) == []
    assert t.counters[f"rx_bad_{reason}"] == 1


def test_bad_trailer_is_counted() -> None:
    data = bytearray(Robot()(Subscribe(lease_ms=1000)))
    data[-8] ^= 1
    t = make_table()
    assert replies(t, bytes(data)) == []
    assert t.counters["rx_bad_bad_trailer"] == 1
    assert t.targets(0) == []


def test_reply_sequence_increases() -> None:
    t = make_table()
    r = Robot()
    seqs = [d.seq for _ in range(5) for d in replies(t, r(Ping(id=1, t1_ns=1)))]
    seqs += [d.seq for d in replies(t, r(Subscribe(lease_ms=100)))]
    assert seqs == list(range(6))


def test_stop_datagrams_for_shutdown() -> None:
    t = make_table()
    r = Robot()
    replies(t, r(Subscribe(lease_ms=1000)), addr=("127.0.0.1", 1))
    replies(t, r(Subscribe(lease_ms=1000)), addr=("127.0.0.1", 2))
    out = t.stop_datagrams("human daemon stopping")
    assert sorted(peer for _, peer in out) == [("127.0.0.1", 1), ("127.0.0.1", 2)]
    for data, _ in out:
        d = decode_datagram(data)
        assert isinstance(d, ControlDatagram)
        assert d.message == Stop(reason="human daemon stopping")
    assert t.targets(0) == []
    assert t.stop_datagrams("again") == []


def test_constructor_checks() -> None:
    with pytest.raises(ValueError, match="session_id"):
        SubscriberTable(
            0, allow=[], lease_s=1, max_subscribers=1, hello=hello, status=lambda: Status(0.0)
        )
    with pytest.raises(ValueError, match="lease_s"):
        SubscriberTable(
            1, allow=[], lease_s=0, max_subscribers=1, hello=hello, status=lambda: Status(0.0)
        )
    with pytest.raises(ValueError, match="max_subscribers"):
        SubscriberTable(
            1, allow=[], lease_s=1, max_subscribers=0, hello=hello, status=lambda: Status(0.0)
        )
    with pytest.raises(ValueError, match="not an IP"):
        SubscriberTable(
            1, allow=["x"], lease_s=1, max_subscribers=1, hello=hello, status=lambda: Status(0.0)
        )


# -- property: random traffic ------------------------------------------------------

ALLOWED_HOSTS = ["10.0.0.1", "10.0.0.2", "::ffff:10.0.0.3", "fd00::1"]
DENIED_HOSTS = ["10.0.1.1", "127.0.0.1", "::1", "::ffff:8.8.8.8", "garbage", "fe80::1%lo"]

SUBSCRIBE = st.builds(Subscribe, lease_ms=st.integers(0, 2**64 - 1), name=st.text(max_size=10))
OTHERS = [
    st.just(Unsubscribe()),
    st.builds(Ping, id=st.integers(0, 2**64 - 1), t1_ns=st.integers(0, 2**64 - 1)),
    st.just(StatusRequest()),
    st.builds(Stop, reason=st.text(max_size=10)),
    st.just(hello(5)),
]
# Half the messages subscribe, so that the table fills up and leases lapse.
MESSAGES = st.sampled_from(range(10)).flatmap(lambda i: SUBSCRIBE if i < 5 else OTHERS[i - 5])


@st.composite
def datagrams(draw: st.DrawFn) -> bytes:
    kind = draw(st.sampled_from(["control"] * 5 + ["flipped", "random", "truncated"]))
    if kind == "random":
        return draw(st.binary(max_size=64))
    msg = draw(MESSAGES)
    data = bytearray(
        encode_control(
            ControlDatagram(draw(st.integers(0, 2**32 - 1)), draw(st.integers(0, 2**32 - 1)), msg)
        )
    )
    if kind == "flipped":
        i = draw(st.integers(0, len(data) - 1))
        data[i] ^= 1 << draw(st.integers(0, 7))
    elif kind == "truncated":
        del data[draw(st.integers(0, len(data) - 1)) :]
    return bytes(data)


@given(
    st.lists(
        st.tuples(
            datagrams(),
            st.sampled_from(ALLOWED_HOSTS * 2 + DENIED_HOSTS),
            st.sampled_from([1, 2, 47700, 65535]),
            st.integers(0, 300 * MS) | st.integers(0, 10 * S),
        ),
        min_size=5,
        max_size=40,
    )
)
def test_random_traffic_never_raises_nor_admits_strangers(
    events: list[tuple[bytes, str, int, int]],
) -> None:
    t = make_table(allow=("10.0.0.0/24", "fd00::/16"), lease_s=2.0, max_subscribers=3)
    now = 0
    for data, host, port, dt in events:
        now += dt
        out = t.handle(data, (host, port), now_ns=now, recv_ns=now)
        if host in DENIED_HOSTS:
            assert out == []
        for reply, peer in out:
            assert peer == (host, port)
            assert isinstance(decode_datagram(reply), ControlDatagram)
        live = t.targets(now)
        assert len(live) <= 3
        assert all(h in ALLOWED_HOSTS for h, _ in live)
        assert all(s.expires_ns > now and s.lease_ms <= 2000 for s in t.subscribers)
