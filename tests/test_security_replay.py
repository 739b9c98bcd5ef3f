"""The replay window: window edges, wrap-around, sessions, and its use in every receive path."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hrc.human.subscriptions import SubscriberTable
from hrc.ops.status_server import StatusServer
from hrc.robot.receiver import FrameReceiver
from hrc.security import ReplayGuard, ReplayWindow
from hrc.wire import (
    ControlDatagram,
    FrameDatagram,
    Hello,
    MacTrailer,
    Status,
    StatusRequest,
    Subscribe,
    encode_control,
    encode_frame,
)

KEY = MacTrailer({1: bytes(32)}, 1)
HUMAN = ("127.0.0.1", 47700)


def test_first_then_duplicates_and_edges() -> None:
    w = ReplayWindow(16)
    assert w.check(100) is None
    assert w.check(100) == "replay"
    assert w.check(85) is None  # 15 behind: the window's last slot
    assert w.check(85) == "replay"
    assert w.check(84) == "too_old"  # 16 behind: outside
    assert w.check(101) is None
    assert w.check(85) == "too_old"  # the window moved on
    assert w.check(99) is None and w.check(99) == "replay"


def test_a_jump_beyond_the_window_forgets_the_old_bits() -> None:
    w = ReplayWindow(16)
    for s in range(10):
        assert w.check(s) is None
    assert w.check(1000) is None
    assert w.check(999) is None
    assert w.check(9) == "too_old"


def test_wrap_around_the_u32_circle() -> None:
    w = ReplayWindow(64)
    assert w.check(2**32 - 2) is None
    assert w.check(1) is None  # 3 ahead across the wrap
    assert w.check(2**32 - 1) is None
    assert w.check(2**32 - 2) == "replay"
    assert w.check(0) is None and w.check(0) == "replay"


def test_bad_sizes() -> None:
    with pytest.raises(ValueError):
        ReplayWindow(0)
    with pytest.raises(ValueError):
        ReplayGuard(max_sessions=0)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(0, 300), min_size=1, max_size=400), st.integers(1, 64))
def test_each_number_is_accepted_at_most_once_and_within_the_window(
    seqs: list[int], size: int
) -> None:
    w = ReplayWindow(size)
    accepted: set[int] = set()
    top = -1
    for s in seqs:
        verdict = w.check(s)
        if verdict is None:
            assert s not in accepted
            assert top < 0 or s > top - size
            accepted.add(s)
            top = max(top, s)
        else:
            assert s in accepted or s <= top - size
            assert verdict == ("too_old" if s <= top - size else "replay")


@settings(max_examples=100, deadline=None)
@given(st.permutations(list(range(32))))
def test_any_reordering_within_the_window_is_accepted_once(order: list[int]) -> None:
    w = ReplayWindow(32)
    assert all(w.check(s) is None for s in order)
    assert all(w.check(s) is not None for s in order)


def test_guard_separates_peers_sessions_kinds_and_evicts() -> None:
    g = ReplayGuard(16, max_sessions=2)
    assert g.check("a", 1, 1, 5) is None
    assert g.check("a", 1, 2, 5) is None  # CONTROL and FRAME numbers are separate
    assert g.check("a", 1, 1, 5) == "replay"
    assert g.check("b", 1, 1, 5) is None  # evicts ("a", 1, 2)
    assert g.evicted == 1 and len(g) == 2
    assert g.check("a", 1, 1, 5) == "replay"  # recently used: remembered


def _frame(session: int, seq: int) -> bytes:
    return encode_frame(FrameDatagram(session, seq, 0, 0, 0, 0, 0, (0, 0, 0, 0, 0)), KEY)


def test_receiver_drops_replays_even_of_an_earlier_session() -> None:
    rx = FrameReceiver(HUMAN, trailer=KEY, replay=ReplayGuard())
    s1 = [_frame(11, k) for k in range(5)]
    s2 = [_frame(22, k) for k in range(5)]
    assert all(rx.receive(d, HUMAN, k) is not None for k, d in enumerate(s1))
    assert all(rx.receive(d, HUMAN, 10 + k) is not None for k, d in enumerate(s2))
    # An attacker replays session 1: it would switch sessions; it is dropped instead.
    assert all(rx.receive(d, HUMAN, 20) is None for d in s1)
    assert rx.counters["drop_replay"] == 5 and rx.counters["sessions_changed"] == 1
    assert rx.session_id == 22


def test_receiver_drops_replayed_control() -> None:
    rx = FrameReceiver(HUMAN, trailer=KEY, replay=ReplayGuard())
    hello = encode_control(ControlDatagram(11, 1, Hello(software="h", markers=())), KEY)
    assert rx.receive(hello, HUMAN, 0) is not None
    assert rx.receive(hello, HUMAN, 1) is None
    assert rx.counters["drop_replay"] == 1


def _table() -> SubscriberTable:
    return SubscriberTable(
        5,
        allow=["127.0.0.0/8"],
        lease_s=3.0,
        max_subscribers=4,
        hello=lambda ms: Hello(software="h", markers=(), lease_ms=ms),
        status=lambda: Status(uptime_s=1.0),
        trailer=KEY,
        replay=ReplayGuard(),
    )


def test_lease_table_needs_the_key_and_drops_replayed_subscribes() -> None:
    t = _table()
    robot = ("127.0.0.1", 40000)
    sub = encode_control(ControlDatagram(77, 1, Subscribe(lease_ms=1000)), KEY)
    assert len(t.handle(sub, robot, 0, 0)) == 1
    assert t.handle(sub, robot, 1, 1) == []  # replayed
    assert t.handle(sub, ("127.0.0.1", 40001), 2, 2) == []  # replayed from another port
    unsigned = encode_control(ControlDatagram(78, 1, Subscribe(lease_ms=1000)))
    forged = MacTrailer({1: bytes([1]) * 32}, 1)
    assert t.handle(unsigned, robot, 3, 3) == []
    assert (
        t.handle(encode_control(ControlDatagram(79, 1, StatusRequest()), forged), robot, 4, 4) == []
    )
    c = t.counters
    assert c["drop_replay"] == 2 and c["rx_bad_bad_trailer_kind"] == 1
    assert c["rx_bad_bad_trailer"] == 1 and c["subscribed"] == 1


def test_status_server_answers_only_key_holders_once() -> None:
    srv = StatusServer(trailer=KEY, replay=ReplayGuard(), clock=lambda: 0.0)
    req = encode_control(ControlDatagram(9, 1, StatusRequest()), KEY)
    reply = srv.answer(req, ("127.0.0.1", 5), lambda: {"security": {"mode": "mac"}})
    assert reply and reply[5] == 1  # sealed with the MAC
    assert srv.answer(req, ("127.0.0.1", 5), dict) == b""  # the replay is not answered
    crc = encode_control(ControlDatagram(9, 2, StatusRequest()))
    assert srv.answer(crc, ("127.0.0.1", 5), dict) is None
