"""The fault model (sans-IO, hypothesis) and the asyncio relay on loopback sockets."""

from __future__ import annotations

import asyncio
import itertools
import random
import socket

import pytest
from conftest import async_wait_until
from hypothesis import given
from hypothesis import strategies as st

from hrc.errors import ConfigError, DecodeError
from hrc.faults import FaultModel, FaultRelay, FaultSpec, garbage_datagram
from hrc.wire import FrameDatagram, decode_datagram, encode_frame

MS = 1_000_000

specs = st.builds(
    FaultSpec,
    loss=st.floats(0, 0.5),
    burst_enter=st.floats(0, 0.1),
    burst_mean=st.floats(1, 10),
    duplicate=st.floats(0, 0.5),
    reorder=st.floats(0, 0.5),
    reorder_delay_s=st.floats(0, 0.05),
    delay_s=st.floats(0, 0.02),
    jitter_s=st.floats(0, 0.02),
    garbage=st.floats(0, 0.3),
    garbage_burst=st.integers(1, 8),
)


def frame(seq: int) -> bytes:
    return encode_frame(
        FrameDatagram(
            session_id=7,
            seq=seq,
            t_send_ns=seq,
            t_glove_ns=seq,
            t_mocap_ns=0,
            mocap_frame=0,
            glove_counter=seq,
            pressures=(1, 2, 3, 4, 5),
        )
    )


def run_model(
    spec: FaultSpec, seed: int, n: int, step_ns: int = MS
) -> tuple[FaultModel, list[bytes]]:
    m = FaultModel(spec, seed)
    out: list[bytes] = []
    for k in range(n):
        m.push(frame(k + 1), k * step_ns)
        out += m.pop_due(k * step_ns)
    return m, out + m.flush()


@given(specs, st.integers(0, 2**32), st.integers(0, 200))
def test_every_datagram_is_accounted_for(spec: FaultSpec, seed: int, n: int) -> None:
    m, out = run_model(spec, seed, n)
    c = m.counters
    assert c["in"] == n
    assert c["passed"] + c["dropped"] + c["dropped_burst"] + c["dropped_blackout"] == n
    assert len(out) == c["out"] == c["passed"] + c["duplicated"] + c["garbage"]
    sent = {frame(k + 1) for k in range(n)}
    genuine = [d for d in out if d in sent]
    hostile = [d for d in out if d not in sent]
    assert len(genuine) == c["passed"] + c["duplicated"]
    assert len(hostile) == c["garbage"]
    for d in hostile:  # garbage never decodes: a CRC-protected receiver drops it
        with pytest.raises(DecodeError):
            decode_datagram(d)
    assert len(m) == 0


@given(specs, st.integers(0, 2**32))
def test_same_seed_same_faults(spec: FaultSpec, seed: int) -> None:
    assert run_model(spec, seed, 80)[1] == run_model(spec, seed, 80)[1]


def test_clean_spec_is_a_wire() -> None:
    _m, out = run_model(FaultSpec(), 0, 50)
    assert out == [frame(k + 1) for k in range(50)]
    assert FaultSpec().clean and not FaultSpec(loss=0.1).clean


def test_loss_rate_and_bursts_are_as_configured() -> None:
    m, _ = run_model(FaultSpec(loss=0.2), 1, 20_000)
    assert 0.18 < m.counters["dropped"] / 20_000 < 0.22
    m, out = run_model(FaultSpec(burst_enter=0.01, burst_mean=8), 2, 20_000)
    seqs = sorted(decode_datagram(d).seq for d in out)  # type: ignore[union-attr]
    gaps = [b - a - 1 for a, b in itertools.pairwise(seqs) if b - a > 1]
    assert 6 < sum(gaps) / len(gaps) < 11  # mean burst ~8 (one more for the entry draw)


def test_reorder_and_duplicates_happen_and_are_counted() -> None:
    m, out = run_model(FaultSpec(reorder=0.1, duplicate=0.1, reorder_delay_s=0.005), 3, 2000)
    seqs = [decode_datagram(d).seq for d in out]  # type: ignore[union-attr]
    overtaken = sum(1 for a, b in itertools.pairwise(seqs) if b < a)
    assert overtaken > 0.5 * m.counters["held_back"] > 50
    assert len(seqs) - len(set(seqs)) == m.counters["duplicated"] > 100


def test_delay_and_jitter_bound_the_release_time() -> None:
    m = FaultModel(FaultSpec(delay_s=0.01, jitter_s=0.005), 4)
    m.push(b"x" * 10, 0)
    assert m.pop_due(9 * MS) == []
    due = m.next_due_ns()
    assert due is not None and 10 * MS <= due <= 15 * MS
    assert m.pop_due(15 * MS) == [b"x" * 10]


def test_blackout_drops_a_window() -> None:
    m = FaultModel(FaultSpec(), 0)
    m.blackout(10 * MS, 20 * MS)
    for k in range(30):
        m.push(frame(k + 1), k * MS)
    assert m.counters["dropped_blackout"] == 10
    with pytest.raises(ConfigError):
        m.blackout(5, 5)


@given(st.binary(max_size=200), st.integers(0, 2**32))
def test_garbage_is_never_the_original(like: bytes, seed: int) -> None:
    rng = random.Random(seed)
    for _ in range(20):
        assert garbage_datagram(rng, like) != like


@pytest.mark.parametrize(
    "kw",
    [
        {"loss": 1.5},
        {"duplicate": -0.1},
        {"delay_s": float("nan")},
        {"burst_mean": 0.5},
        {"garbage_burst": 0},
        {"jitter_s": 100.0},
    ],
)
def test_bad_specs_are_config_errors(kw: dict[str, float]) -> None:
    with pytest.raises(ConfigError):
        FaultSpec(**kw)  # type: ignore[arg-type]


async def _relay_round_trip(spec: FaultSpec, n: int) -> tuple[list[bytes], list[bytes], dict]:
    """A fake human (echo of what a robot sends, then n FRAMEs) behind the relay."""
    loop = asyncio.get_running_loop()
    up = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    up.bind(("127.0.0.1", 0))
    up.setblocking(False)
    robot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    robot.bind(("127.0.0.1", 0))
    robot.setblocking(False)
    got_up: list[bytes] = []
    got_down: list[bytes] = []
    async with FaultRelay(up.getsockname(), down=spec, seed=5) as relay:

        async def read_down() -> None:
            while True:  # read as it comes: a full socket buffer would drop datagrams
                d, src = await loop.sock_recvfrom(robot, 2048)
                assert src == relay.address  # the robot sees one peer: the relay
                got_down.append(d)

        reader = asyncio.create_task(read_down())
        robot.sendto(b"subscribe", relay.address)
        data, back = await asyncio.wait_for(loop.sock_recvfrom(up, 2048), 30)
        got_up.append(data)
        for k in range(n):
            up.sendto(frame(k + 1), back)
            if k % 10 == 9:  # flow control: at most 10 in flight, so no socket overflows
                await async_wait_until(
                    lambda k=k: relay.counters["down"].get("in", 0) > k, what="the relay reading"
                )
        def settled() -> bool:
            c = relay.counters["down"]
            return c.get("in", 0) == n and len(relay.down_model) == 0 and len(got_down) == c["out"]

        await async_wait_until(settled, what="the relay to pass everything on")
        reader.cancel()
        counters = relay.counters
    up.close()
    robot.close()
    return got_up, got_down, counters


def test_relay_forwards_both_ways_from_the_address_the_robot_expects() -> None:
    got_up, got_down, c = asyncio.run(_relay_round_trip(FaultSpec(), 200))
    assert got_up == [b"subscribe"]
    assert got_down == [frame(k + 1) for k in range(200)]
    assert c["down"]["out"] == c["down"]["in"] == 200


def test_relay_applies_and_counts_faults_on_real_sockets() -> None:
    spec = FaultSpec(loss=0.2, duplicate=0.05, reorder=0.05, jitter_s=0.002, garbage=0.02)
    _, got, c = asyncio.run(_relay_round_trip(spec, 1000))
    d = c["down"]
    assert len(got) == d["out"] == d["passed"] + d.get("duplicated", 0) + d.get("garbage", 0)
    assert 120 < d["dropped"] < 280
    bad = 0
    for data in got:
        try:
            decode_datagram(data)
        except DecodeError:
            bad += 1
    assert bad == d["garbage"] > 0
