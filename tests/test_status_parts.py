"""Status answers in numbered parts (SPEC.md 5.3): the counter ranking, split and
reassembly (hypothesis: any counters, parts in any order, duplicated, one
missing), the answering side (one datagram per request, kept answers, strangers
unanswered), the golden vectors of a three-part answer, and the client over
loopback against a server that loses parts."""

from __future__ import annotations

import asyncio
import itertools
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from hrc.cli.status_output import show_status, status_document
from hrc.errors import DecodeError, TransportError
from hrc.human.status_client import (
    StatusAnswer,
    StatusIncompleteError,
    query_status,
    query_status_answer,
)
from hrc.human.subscriptions import SubscriberTable
from hrc.ops.status_server import StatusServer
from hrc.wire import (
    ControlDatagram,
    Hello,
    Status,
    StatusRequest,
    decode_datagram,
    encode_control,
)
from hrc.wire.constants import CONTROL_HEADER_SIZE, CONTROL_MAX_BODY, CONTROL_MAX_SIZE, TRAILER_SIZE
from hrc.wire.control import STATUS_MAX_PARTS, Scalar
from hrc.wire.status_answers import StatusAnswers
from hrc.wire.status_parts import OMITTED, StatusAssembler, merge_parts, split_status
from hrc.wire.status_rank import CLASSES, counter_class, is_zero, rank_counters

VECTORS = Path(__file__).resolve().parents[1] / "protocol" / "vectors"
PEER = ("127.0.0.1", 40001)


def body_len(st_: Status) -> int:
    return len(encode_control(ControlDatagram(1, 0, st_))) - CONTROL_HEADER_SIZE - TRAILER_SIZE


def decoded(st_: Status, seq: int = 0) -> Status:
    """``st_`` through the wire and back."""
    d = decode_datagram(encode_control(ControlDatagram(9, seq, st_)))
    assert isinstance(d, ControlDatagram) and isinstance(d.message, Status)
    return d.message


# -- ranking ------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "cls"),
    [
        ("fault", "health"),
        ("servo_alive", "health"),
        ("control_rx_bad_bad_trailer", "security"),
        ("drop_bad_trailer", "security"),
        ("security_drop_replay", "security"),
        ("security.mode", "security"),
        ("dropped.drop_unknown_sender", "security"),
        ("control_rx_denied", "security"),
        ("lost", "loss"),
        ("dropped.drop_late", "loss"),
        ("tap_zenoh_dropped", "loss"),
        ("tap_mcap_errors", "loss"),
        ("dashboard_dropped_clients", "loss"),
        ("servo.deadline_misses", "loss"),
        ("glove_resyncs", "loss"),
        ("frame_glove_gaps", "loss"),
        ("tap_lsl_written", "other"),
        ("datagrams_sent", "other"),
        ("glove_rate_hz", "other"),
        ("servo.period_error_us.p99", "other"),  # a measurement, not a count of errors
        ("servo.lateness_us.max", "other"),
    ],
)
def test_counter_classes(name: str, cls: str) -> None:
    assert CLASSES[counter_class(name)] == cls


def test_rank_puts_security_and_loss_first_and_folds_zeros_last() -> None:
    counters: dict[str, Scalar] = {
        "datagrams_sent": 900,
        "glove_rate_hz": 0.0,  # a measurement: not folded
        "subscribers": 0,
        "tap_mcap_written": 300,
        "tap_mcap_dropped": 4,
        "control_rx_bad_short": 0,
        "capture_failed": "",
        "servo_alive": False,  # a state: not folded
        "control_rx_bad_bad_trailer": 2,
        "lost": 7,
        "security_mode": "mac",
    }
    ranked = rank_counters(counters)
    assert ranked == counters  # the same counters, only the order changes
    assert list(ranked) == [
        "servo_alive",
        "control_rx_bad_bad_trailer",
        "security_mode",
        "tap_mcap_dropped",
        "lost",
        "datagrams_sent",
        "glove_rate_hz",
        "tap_mcap_written",
        "control_rx_bad_short",
        "capture_failed",
        "subscribers",
    ]
    assert [is_zero(v) for v in (0, "", 0.0, False, -1, "x")] == [1, 1, 0, 0, 0, 0]


@given(st.dictionaries(st.text(max_size=12), st.integers(-3, 3) | st.just(""), max_size=40))
def test_rank_is_a_stable_permutation(counters: dict[str, Scalar]) -> None:
    ranked = list(rank_counters(counters))
    assert sorted(ranked) == sorted(counters)
    keys = [(is_zero(counters[k]), counter_class(k)) for k in ranked]
    assert keys == sorted(keys)
    order = list(counters)
    for a, b in itertools.pairwise(ranked):  # ties keep the daemon's order
        if (is_zero(counters[a]), counter_class(a)) == (is_zero(counters[b]), counter_class(b)):
            assert order.index(a) < order.index(b)


# -- split and reassemble ----------------------------------------------------------------

names = st.text(max_size=40).filter(lambda k: k != OMITTED)
values = st.one_of(
    st.integers(-(2**63), 2**64 - 1),
    st.floats(allow_nan=False, allow_infinity=False),
    st.text(max_size=60),
    st.booleans(),
)


@st.composite
def counter_dicts(draw: st.DrawFn) -> dict[str, Scalar]:
    """Any counters; half the time hundreds of them (several parts, at times over
    the bound), names and values drawn like the rest."""
    some = draw(st.dictionaries(names, values, max_size=40))
    if draw(st.booleans()):
        n = draw(st.integers(60, 700))
        prefix = draw(st.text(max_size=16))
        vals = draw(st.lists(values, min_size=1, max_size=8))
        some |= {f"{prefix}{i:04d}": vals[i % len(vals)] for i in range(n)}
    some.pop(OMITTED, None)
    return some


def check_limits(parts: list[Status], total: int) -> None:
    assert 1 <= len(parts) <= STATUS_MAX_PARTS
    for k, p in enumerate(parts, start=1):
        assert body_len(p) <= CONTROL_MAX_BODY
        assert len(p.counters) <= 64
        assert decoded(p) == p  # every part is a valid status on its own
        if len(parts) > 1:
            assert (p.part, p.parts, p.total, p.answer) == (k, len(parts), total, 77)


@given(counter_dicts(), st.floats(0, 1e9), st.randoms(use_true_random=False))
def test_any_counters_split_into_parts_that_reassemble(
    counters: dict[str, Scalar], uptime: float, rnd: Any
) -> None:
    parts = split_status(uptime, counters, answer=77)
    check_limits(parts, len(counters))
    shuffled = [decoded(p, i) for i, p in enumerate(parts)]
    rnd.shuffle(shuffled)
    whole = merge_parts(shuffled)
    got = dict(whole.counters)
    omitted = got.pop(OMITTED, 0)
    if omitted == 0:
        assert got == counters and list(got) == list(counters)  # order kept: rank order
    else:  # more than 8 parts hold: the lowest-ranked are left out, and counted
        assert len(parts) == STATUS_MAX_PARTS
        assert list(got) == list(counters)[: len(got)]
        assert len(got) + omitted == len(counters)
    assert whole.uptime_s == uptime


@given(counter_dicts(), st.data())
def test_assembler_takes_parts_in_any_order_with_duplicates(
    counters: dict[str, Scalar], data: st.DataObject
) -> None:
    parts = split_status(1.0, counters, answer=5)
    arrivals = data.draw(st.permutations(parts))
    arrivals += data.draw(st.lists(st.sampled_from(parts), max_size=5))  # late duplicates
    asm = StatusAssembler()
    done = [w for p in arrivals if (w := asm.add(0xABC, p)) is not None]
    assert done[0] == merge_parts(parts)
    if len(parts) == 1:  # a one-part answer is whole each time it comes
        assert done == [done[0]] * len(arrivals)
    else:  # once: every other arrival is a duplicate or late, and counted as such
        assert len(done) == 1
        assert asm.counters["parts"] == len(parts)
        extra = len(arrivals) - len(parts)
        assert asm.counters["duplicate"] + asm.counters["late"] == extra
        assert asm.missing() == () and asm.partial() is None


@given(counter_dicts().filter(lambda c: len(split_status(1.0, c, answer=5)) > 1), st.data())
def test_a_missing_part_is_reported_never_dropped_silently(
    counters: dict[str, Scalar], data: st.DataObject
) -> None:
    parts = split_status(1.0, counters, answer=5)
    lost = data.draw(st.sampled_from(parts))
    asm = StatusAssembler()
    assert all(asm.add(1, p) is None for p in parts if p is not lost)
    assert asm.missing() == (lost.part,)
    partial = asm.partial()
    assert partial is not None and partial.missing == (lost.part,)
    got = dict(partial.status.counters)
    # What did not arrive is counted: the lost part's counters (and any over the bound).
    assert got.pop(OMITTED) == len(counters) - len(got)
    assert all(counters[k] == v for k, v in got.items())
    assert set(lost.counters) - {OMITTED} <= set(counters) - set(got)


def test_one_part_answers_keep_the_v1_form() -> None:
    small: dict[str, Scalar] = {"frames": 3, "mode": "sim"}
    [only] = split_status(2.0, small, answer=9)
    assert only == Status(uptime_s=2.0, counters=small)  # no part fields on the wire
    assert b"answer" not in encode_control(ControlDatagram(1, 0, only))


def test_an_old_client_reading_one_datagram_gets_the_highest_ranked() -> None:
    counters = rank_counters(
        {f"rx_count_{i:03d}": i for i in range(120)} | {"control_rx_bad_bad_trailer": 14}
    )
    parts = split_status(5.0, counters, answer=3)
    assert len(parts) > 1
    first = decoded(parts[0])  # what a v1.0 client sees: a plain status
    assert next(iter(first.counters)) == "control_rx_bad_bad_trailer"
    assert first.counters[OMITTED] == len(counters) - (len(first.counters) - 1)
    legacy = split_status(5.0, counters, answer=3, max_parts=1)
    assert len(legacy) == 1 and legacy[0].parts == 1
    assert legacy[0].counters[OMITTED] == 121 - (len(legacy[0].counters) - 1)


def test_counters_that_cannot_be_encoded_are_counted() -> None:
    counters: dict[str, Scalar] = {"ok": 1, "long": "x" * 300, "k" * 300: 2, "nan": float("nan")}
    [only] = split_status(1.0, counters, answer=1)
    assert only.counters == {"ok": 1, OMITTED: 3}


def test_too_many_counters_are_bounded_and_counted() -> None:
    many: dict[str, Scalar] = {f"counter_with_a_long_name_{i:05d}": i + 1 for i in range(2000)}
    parts = split_status(1.0, many, answer=1)
    assert len(parts) == STATUS_MAX_PARTS
    whole = merge_parts(parts)
    assert whole.counters[OMITTED] == 2000 - (len(whole.counters) - 1)


def test_parts_that_disagree_are_refused() -> None:
    parts = split_status(1.0, {f"c{i:04d}": i + 1 for i in range(200)}, answer=4)
    other = Status(uptime_s=1.0, counters={}, answer=4, part=2, parts=len(parts) + 1, total=9)
    with pytest.raises(ValueError, match="disagree"):
        merge_parts([parts[0], other])
    with pytest.raises(ValueError, match="missing"):
        merge_parts(parts[:-1])
    asm = StatusAssembler()
    asm.add(1, parts[0])
    assert asm.add(1, other) is None and asm.counters["inconsistent"] == 1


@pytest.mark.parametrize(
    "fields",
    [
        {"part": 3, "parts": 2},
        {"part": 0, "parts": 2},
        {"part": 1, "parts": 9},
        {"part": 1, "parts": 0},
    ],
)
def test_part_numbers_out_of_range_are_refused(fields: dict[str, int]) -> None:
    with pytest.raises(ValueError, match="part"):
        Status(uptime_s=1.0, answer=1, **fields)
    with pytest.raises(ValueError, match="part"):
        StatusRequest(answer=1, part=9)


# -- the golden vectors ------------------------------------------------------------------


def test_the_three_part_vectors_reassemble() -> None:
    got = []
    for k in (3, 1, 2):
        d = decode_datagram((VECTORS / f"control_status_part_{k}_of_3.bin").read_bytes())
        assert isinstance(d, ControlDatagram) and isinstance(d.message, Status)
        got.append(d.message)
    whole = merge_parts(got)
    assert whole.counters == {
        "control_rx_bad_bad_trailer": 3,
        "drop_replay": 1,
        "tap_zenoh_dropped": 12,
        "frames_sent": 313_200,
        "glove_rate_hz": 86.96,
        "subscribers": 0,
    }
    assert list(whole.counters) == list(rank_counters(whole.counters))  # ranked as sent
    req = decode_datagram((VECTORS / "control_status_request_part.bin").read_bytes())
    assert isinstance(req, ControlDatagram) and req.message == StatusRequest(answer=42, part=2)
    exp = json.loads((VECTORS / "control_status_request_part.json").read_text())
    assert exp["fields"] == {"answer": 42, "part": 2}
    for name in ("control_status_part_over_parts", "control_status_parts_over_max"):
        with pytest.raises(DecodeError) as info:
            decode_datagram((VECTORS / f"{name}.bin").read_bytes())
        assert info.value.reason == "bad_field"


# -- the answering side -------------------------------------------------------------------


BIG: dict[str, Scalar] = {f"glove_counter_{i:03d}": i + 1 for i in range(150)}


def test_answers_are_kept_for_their_parts_then_forgotten() -> None:
    answers = StatusAnswers(ttl_s=10.0, first_id=100)
    calls = []

    def snapshot() -> Status:
        calls.append(1)
        return Status(uptime_s=float(len(calls)), counters=BIG)

    first = answers.reply(StatusRequest(), 0.0, snapshot)
    assert (first.answer, first.part) == (100, 1) and first.parts > 1
    rest = [answers.reply(StatusRequest(100, k), 1.0, snapshot) for k in range(2, first.parts + 1)]
    assert len(calls) == 1  # the same snapshot: one consistent answer
    assert merge_parts([first, *rest]).counters == BIG
    again = answers.reply(StatusRequest(100, 2), 1.0, snapshot)
    assert again == rest[0] and answers.counters["parts"] == first.parts
    late = answers.reply(StatusRequest(100, 2), 11.0, snapshot)  # past ttl_s
    assert (late.answer, late.part) == (101, 1) and len(calls) == 2
    assert answers.counters["expired"] == 1 and answers.counters["new"] == 2


def table(counters: dict[str, Scalar]) -> SubscriberTable:
    return SubscriberTable(
        0xC0FFEE,
        allow=("127.0.0.1/32",),
        lease_s=3.0,
        max_subscribers=4,
        hello=lambda ms: Hello(software="t", markers=(), lease_ms=ms),
        status=lambda: Status(uptime_s=1.0, counters=counters),
    )


def request(msg: StatusRequest, seq: int = 1) -> bytes:
    return encode_control(ControlDatagram(0x77, seq, msg))


def test_every_request_draws_at_most_one_datagram() -> None:
    # Amplification (docs/security.md): one reply per request, never bigger than one
    # CONTROL datagram; a stranger gets nothing at all.
    t = table(BIG)
    server = StatusServer(max_per_s=1000.0)
    asks = [StatusRequest(), *(StatusRequest(a, k) for a in (0, 1, 2**31) for k in (1, 2, 8))]
    for seq, msg in enumerate(asks):
        data = request(msg, seq)
        replies = t.handle(data, PEER, seq, seq)
        assert len(replies) == 1 and len(replies[0][0]) <= CONTROL_MAX_SIZE
        one = server.answer(data, PEER, lambda: BIG)
        assert one and len(one) <= CONTROL_MAX_SIZE
        assert t.handle(data, ("10.9.8.7", 4000), seq, seq) == []
        assert server.answer(data, ("10.9.8.7", 4000), lambda: BIG) is None


def test_the_human_table_serves_every_part_of_one_answer() -> None:
    t = table(BIG)
    [(data, _)] = t.handle(request(StatusRequest()), PEER, 0, 0)
    first = decode_datagram(data)
    assert isinstance(first, ControlDatagram) and isinstance(first.message, Status)
    parts = [first.message]
    for k in range(2, first.message.parts + 1):
        [(data, _)] = t.handle(request(StatusRequest(first.message.answer, k), k), PEER, k, k)
        d = decode_datagram(data)
        assert isinstance(d, ControlDatagram) and isinstance(d.message, Status)
        parts.append(d.message)
    assert merge_parts(parts).counters == BIG
    c = t.counters
    assert c["status_new"] == 1 and c["status_split"] == 1
    assert c["status_parts"] == len(parts) - 1


# -- the client over loopback ----------------------------------------------------------------


class LossyServer(asyncio.DatagramProtocol):
    """A SubscriberTable on 127.0.0.1 whose replies are dropped when ``drop`` says so."""

    def __init__(self, counters: dict[str, Scalar], drop: Callable[[Status, int], bool]) -> None:
        self.table = table(counters)
        self.drop = drop
        self.sent: list[Status] = []
        self.transport: Any = None

    def connection_made(self, transport: Any) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        now = time.monotonic_ns()
        for reply, peer in self.table.handle(data, addr, now, now):
            d = decode_datagram(reply)
            assert isinstance(d, ControlDatagram) and isinstance(d.message, Status)
            seen = sum(
                1 for s in self.sent if (s.answer, s.part) == (d.message.answer, d.message.part)
            )
            self.sent.append(d.message)
            if not self.drop(d.message, seen):
                self.transport.sendto(reply, peer)


async def lossy(
    counters: dict[str, Scalar], drop: Callable[[Status, int], bool]
) -> tuple[Any, LossyServer, int]:
    loop = asyncio.get_running_loop()
    transport, proto = await loop.create_datagram_endpoint(
        lambda: LossyServer(counters, drop), local_addr=("127.0.0.1", 0)
    )
    return transport, proto, transport.get_extra_info("sockname")[1]


def test_client_resends_for_a_lost_part() -> None:
    async def go() -> tuple[StatusAnswer, LossyServer]:
        # Part 2 is lost the first time it is sent: the client asks again.
        transport, server, port = await lossy(BIG, lambda s, seen: s.part == 2 and seen == 0)
        try:
            got = await query_status_answer("127.0.0.1", port, timeout_s=10.0, resend_s=0.05)
        finally:
            transport.close()
        return got, server

    got, server = asyncio.run(asyncio.wait_for(go(), 20))
    assert got.complete and got.parts > 1
    assert got.status.counters == BIG
    assert sum(1 for s in server.sent if s.part == 2) == 2


def test_client_reports_a_part_that_never_arrives() -> None:
    async def go() -> tuple[StatusAnswer, Exception]:
        transport, _, port = await lossy(BIG, lambda s, seen: s.part == 2)
        try:
            got = await query_status_answer("127.0.0.1", port, timeout_s=0.4, resend_s=0.05)
            with pytest.raises(StatusIncompleteError) as info:
                await query_status("127.0.0.1", port, timeout_s=0.4, resend_s=0.05)
        finally:
            transport.close()
        return got, info.value

    got, exc = asyncio.run(asyncio.wait_for(go(), 20))
    assert not got.complete and got.missing == (2,)
    assert isinstance(exc, TransportError)
    assert "part(s) 2 of" in str(exc) and "did not arrive" in str(exc)
    c = dict(got.status.counters)
    assert c.pop(OMITTED) == len(BIG) - len(c)  # the missing counters are counted
    assert all(BIG[k] == v for k, v in c.items())


def test_cli_output_flat_and_json(capsys: pytest.CaptureFixture[str]) -> None:
    parts = split_status(4.0, rank_counters(BIG | {"drop_replay": 2, "idle": 0}), answer=8)
    whole = StatusAnswer(merge_parts(parts), parts=len(parts))
    assert show_status(whole, as_json=False, host="h", port=1) == 0
    flat = json.loads(capsys.readouterr().out)
    assert list(flat)[:2] == ["uptime_s", "drop_replay"] and list(flat)[-1] == "idle"
    assert show_status(whole, as_json=True, host="h", port=1) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["complete"] is True and doc["parts"] == len(parts) and doc["missing_parts"] == []
    assert doc["counters"] == BIG | {"drop_replay": 2, "idle": 0}  # zeros included
    asm = StatusAssembler()
    for p in parts[:-1]:
        asm.add(1, p)
    partial = asm.partial()
    assert partial is not None
    incomplete = StatusAnswer(partial.status, parts=partial.parts, missing=partial.missing)
    with pytest.raises(StatusIncompleteError, match="incomplete"):
        show_status(incomplete, as_json=True, host="h", port=1)
    doc = json.loads(capsys.readouterr().out)  # printed before the error
    assert doc["complete"] is False and doc["missing_parts"] == [len(parts)]
    assert doc["counters_omitted"] == len(parts[-1].counters)
    assert OMITTED not in status_document(incomplete)["counters"]
