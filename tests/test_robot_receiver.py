"""Robot-side validation of datagrams and NTP-style clock sync (sans-IO)."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from hrc.robot.clock_sync import ClockSync
from hrc.robot.receiver import FrameReceiver
from hrc.wire import ControlDatagram, FrameDatagram, Pong, Stop, encode_control, encode_frame

HUMAN = ("127.0.0.1", 47700)


def frame(seq: int, session: int = 7, t_send: int = 0) -> bytes:
    return encode_frame(FrameDatagram(session, seq, t_send, 0, 0, 0, seq, (1, 2, 3, 4, 5)))


def test_accepts_in_order_and_counts_loss() -> None:
    r = FrameReceiver(HUMAN)
    got = [r.receive(frame(s), HUMAN, 1000 + s) for s in (1, 2, 3, 6)]
    assert all(g is not None for g in got)
    assert [g.lost_before for g in got] == [0, 0, 0, 2]  # type: ignore[union-attr]
    assert got[0].new_session and not got[1].new_session  # type: ignore[union-attr]
    assert r.counters["lost"] == 2


def test_drops_duplicates_reordered_unknown_and_bad() -> None:
    r = FrameReceiver(HUMAN)
    assert r.receive(frame(5), HUMAN, 1) is not None
    assert r.receive(frame(5), HUMAN, 2) is None
    assert r.receive(frame(4), HUMAN, 3) is None
    assert r.receive(frame(6), ("127.0.0.2", 47700), 4) is None
    assert r.receive(frame(6), ("127.0.0.1", 1), 4) is None
    bad = bytearray(frame(6))
    bad[50] ^= 1
    assert r.receive(bytes(bad), HUMAN, 5) is None
    assert r.receive(b"\x00" * 3, HUMAN, 5) is None
    c = r.counters
    assert c["drop_duplicate"] == 1 and c["drop_reordered"] == 1
    assert c["drop_unknown_sender"] == 2 and c["drop_bad_trailer"] == 1 and c["drop_short"] == 1
    assert r.receive(frame(6), HUMAN, 6) is not None


def test_sequence_wraps_around() -> None:
    r = FrameReceiver(HUMAN)
    assert r.receive(frame(0xFFFFFFFF), HUMAN, 1) is not None
    got = r.receive(frame(0), HUMAN, 2)
    assert got is not None and got.lost_before == 0  # type: ignore[union-attr]
    assert r.receive(frame(0xFFFFFFFE), HUMAN, 3) is None  # behind: reordered


def test_new_session_resets_and_is_announced_once() -> None:
    r = FrameReceiver(HUMAN)
    r.receive(frame(100, session=1), HUMAN, 1)
    got = r.receive(frame(1, session=2), HUMAN, 2)
    assert got is not None and got.new_session  # type: ignore[union-attr]
    assert r.counters["sessions_changed"] == 1
    nxt = r.receive(frame(2, session=2), HUMAN, 3)
    assert nxt is not None and not nxt.new_session  # type: ignore[union-attr]


def test_late_frames_dropped_and_staleness() -> None:
    r = FrameReceiver(HUMAN, stale_ns=100, max_age_ns=50)
    assert r.stale(0)
    assert r.receive(frame(1), HUMAN, 1000, sent_robot_ns=990) is not None
    assert not r.stale(1050)
    assert r.receive(frame(2), HUMAN, 2000, sent_robot_ns=1000) is None
    assert r.counters["drop_late"] == 1
    assert r.stale(1101)
    assert r.receive(frame(1), HUMAN, 2001) is None  # older than the late one: reordered


def test_control_passes_through() -> None:
    r = FrameReceiver(HUMAN)
    got = r.receive(encode_control(ControlDatagram(7, 1, Stop("bye"))), HUMAN, 1)
    assert isinstance(got, ControlDatagram)


@given(st.lists(st.tuples(st.integers(0, 40), st.integers(1, 3)), max_size=60))
def test_property_never_accepts_a_seq_twice_in_a_session(events: list[tuple[int, int]]) -> None:
    r = FrameReceiver(HUMAN)
    seen: set[tuple[int, int]] = set()
    for k, (seq, session) in enumerate(events):
        got = r.receive(frame(seq, session=session), HUMAN, k)
        if got is not None:
            key = (session, seq)
            assert key not in seen or got.new_session  # type: ignore[union-attr]
            if got.new_session:  # type: ignore[union-attr]
                seen = {k2 for k2 in seen if k2[0] != session}
            seen.add(key)


@given(st.binary(max_size=200))
def test_property_garbage_never_raises(blob: bytes) -> None:
    FrameReceiver(HUMAN).receive(blob, HUMAN, 0)


def test_clock_sync_offset_and_rtt() -> None:
    cs = ClockSync()
    # Human clock is 5 s ahead; 100 us each way; 20 us in the daemon.
    pid, t1 = cs.ping(1_000_000)
    s = cs.pong(
        Pong(pid, t1, t1 + 5_000_000_000 + 100_000, t1 + 5_000_000_000 + 120_000), t1 + 220_000
    )
    assert s is not None
    assert s.rtt_ns == 200_000
    assert s.offset_ns == 5_000_000_000
    # A slower exchange with asymmetric delay does not replace the best estimate.
    pid, t1 = cs.ping(2_000_000)
    cs.pong(
        Pong(pid, t1, t1 + 5_000_000_000 + 900_000, t1 + 5_000_000_000 + 920_000), t1 + 1_020_000
    )
    assert cs.best is not None and cs.best.offset_ns == 5_000_000_000
    assert cs.to_robot_ns(6_000_000_000) == 1_000_000_000
    assert cs.pong(Pong(999, 0, 0, 0), 0) is None
    assert cs.counters["unmatched_pongs"] == 1
