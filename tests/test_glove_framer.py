"""GloveFramer, tested as pymodbus tests its framers: whole, split at every offset,
byte by byte, with garbage before/inside/after, every value, static hands, lost and
flipped bytes, stalls; plus hypothesis properties and the sample captures."""

from __future__ import annotations

import json
import random
from pathlib import Path

import pytest
from glove_streams import BurstPlan, Reads, build_reads
from hypothesis import HealthCheck, given, note, settings
from hypothesis import strategies as st

from hrc.capture import open_capture
from hrc.glove.framer import GloveFramer
from hrc.glove.link_model import LinkFaults, SentMessage, simulate_link
from hrc.glove.message import BURST_SIZE, GloveFrame, encode_burst
from hrc.glove.scoring import score_frames

P = tuple[int, int, int, int, int]
MSGS: list[P] = [(10, 20, 30, 40, 50), (11, 21, 31, 41, 51), (0, 255, 0, 255, 0), (255, 1, 2, 3, 4)]


def feed_all(
    reads: Reads, *, timed: bool = True, framer: GloveFramer | None = None, ticks: bool = True
) -> list[GloveFrame]:
    """Feed reads as a transport does: with ``ticks``, also the timer that tells the
    framer a silence passed after a read while it was waiting."""
    f = framer or GloveFramer()
    out: list[GloveFrame] = []
    prev: float | None = None
    for t, data in reads:
        if timed and ticks and prev is not None and f.pending and t - prev > f.silence_s:
            out += f.tick(prev + f.silence_s)
        out += f.feed(data, t if timed else None)
        prev = t
    return out + f.flush()


def values(frames: list[GloveFrame]) -> list[tuple[int, ...]]:
    return [fr.pressures for fr in frames]


def clean_reads(msgs: list[P]) -> Reads:
    return build_reads([BurstPlan(m) for m in msgs])[0]


# -- whole / split / byte by byte -------------------------------------------------


@pytest.mark.parametrize("timed", [True, False])
def test_whole_stream_in_one_read_untimed_and_per_burst_timed(timed: bool) -> None:
    reads = clean_reads(MSGS)
    if not timed:
        reads = [(0.0, b"".join(d for _, d in reads))]
    assert values(feed_all(reads, timed=timed)) == MSGS


@pytest.mark.parametrize("offset", range(1, BURST_SIZE))
def test_every_burst_split_at_every_offset(offset: int) -> None:
    reads, _ = build_reads([BurstPlan(m, splits=[offset]) for m in MSGS])
    assert values(feed_all(reads)) == MSGS
    assert values(feed_all(reads, timed=False)) == MSGS


@pytest.mark.parametrize("cut", range(1, 4 * BURST_SIZE))
def test_untimed_stream_split_in_two_anywhere(cut: int) -> None:
    data = b"".join(encode_burst(m) for m in MSGS)
    reads = [(0.0, data[:cut]), (0.0, data[cut:])]
    assert values(feed_all(reads, timed=False)) == MSGS


def test_byte_by_byte() -> None:
    reads, _ = build_reads([BurstPlan(m, splits=range(1, BURST_SIZE)) for m in MSGS])
    assert all(len(d) == 1 for _, d in reads)
    assert values(feed_all(reads)) == MSGS
    assert values(feed_all(reads, timed=False)) == MSGS


def test_frame_time_is_the_read_that_completed_it() -> None:
    reads, _ = build_reads([BurstPlan(m, splits=[5]) for m in MSGS])
    frames = feed_all(reads)
    completing = [t for t, _ in reads][1::2]
    assert [fr.time for fr in frames] == completing
    assert [fr.offset for fr in frames] == [k * BURST_SIZE for k in range(len(MSGS))]


# -- garbage ----------------------------------------------------------------------


@pytest.mark.parametrize(
    "garbage", [b"\x00", b"\xff", b"\xff\xff\xff", bytes(range(250, 256)), b"1\xff\x02"]
)
def test_garbage_before_between_and_after(garbage: bytes) -> None:
    plans = [BurstPlan((5, 5, 5, 5, 5), garbage_after=garbage)] + [
        BurstPlan(m, garbage_after=garbage) for m in MSGS
    ]
    reads, _ = build_reads(plans)
    reads.insert(0, (reads[0][0] - 0.02, garbage))
    frames = feed_all(reads)
    assert values(frames) == [(5, 5, 5, 5, 5), *MSGS]


def test_garbage_inside_a_burst_loses_only_that_message() -> None:
    reads, _ = build_reads([BurstPlan(m) for m in MSGS * 3])
    t, d = reads[5]
    reads[5] = (t, d[:4] + b"\x07\xff" + d[4:])
    got = values(feed_all(reads))
    expect = MSGS * 3
    del expect[5]
    assert got == expect


def test_garbage_only_yields_nothing_and_counts_discards() -> None:
    rng = random.Random(3)
    f = GloveFramer()
    junk = bytes(rng.randrange(255) for _ in range(5000))  # no 0xFF at all
    assert f.feed(junk, 1.0) == []
    assert f.flush() == []
    assert f.counters.bytes_discarded == len(junk)


# -- values and static hands ------------------------------------------------------


def test_every_pressure_value_including_255_on_every_finger() -> None:
    msgs: list[P] = []
    for v in range(256):
        for finger in range(5):
            p = [(v * 7 + finger * 31) % 256] * 5
            p[finger] = v
            msgs.append((p[0], p[1], p[2], p[3], p[4]))
    reads = clean_reads(msgs)
    assert values(feed_all(reads)) == msgs
    assert values(feed_all(reads, timed=False)) == msgs


@pytest.mark.parametrize(
    "static",
    [
        (255, 255, 255, 255, 255),
        (255, 0, 0, 0, 0),
        (0, 0, 0, 0, 255),
        (255, 7, 255, 7, 255),
        (0, 0, 0, 0, 0),
    ],
)
def test_static_hand_with_255_timed(static: P) -> None:
    reads = clean_reads([static] * 50)
    assert values(feed_all(reads)) == [static] * 50


@pytest.mark.parametrize("start", range(BURST_SIZE))
def test_static_255_hand_started_mid_stream_never_yields_shifted_values(start: int) -> None:
    static: P = (255, 40, 255, 41, 255)
    reads = clean_reads([static] * 30)
    t0, d0 = reads[0]
    reads[0] = (t0, d0[start:])
    frames = feed_all(reads)
    assert set(values(frames)) == {static}
    assert len(frames) >= 28
    # Without timing a periodic stream has several equally valid phases: the
    # framer must then refuse rather than guess (it may emit nothing at all).
    assert set(values(feed_all(reads, timed=False))) <= {static}


def test_untimed_ambiguity_is_real_and_timing_resolves_it() -> None:
    """Without timing two histories give identical bytes (docs/glove-framing.md):
    static (a,b,c,d,255), or static (255,a,b,c,d) whose first burst lost its thumb
    byte. With arrival times the framer tells them apart."""
    x: P = (1, 2, 3, 4, 255)
    y: P = (255, 1, 2, 3, 4)
    reads_x, _ = build_reads([BurstPlan(x) for _ in range(20)])
    reads_y, _ = build_reads([BurstPlan(y, lost=[1])] + [BurstPlan(y) for _ in range(20)])
    bytes_x = b"".join(d for _, d in reads_x)
    bytes_y = b"".join(d for _, d in reads_y)
    common = min(len(bytes_x), len(bytes_y))
    assert bytes_x[:common] == bytes_y[:common]  # the very same bytes
    # ... so without timing a framer can decode at most one of them right (ours
    # keeps the phase that explains the most bursts: here x's).
    assert set(values(feed_all([(0.0, bytes_x)], timed=False))) <= {x}
    assert set(values(feed_all(reads_x))) == {x}
    assert set(values(feed_all(reads_y))) == {y}


# -- lost and flipped bytes, stalls -----------------------------------------------


@pytest.mark.parametrize("lost", range(BURST_SIZE))
@pytest.mark.parametrize(
    "p", [(255, 1, 2, 3, 4), (1, 2, 3, 4, 255), (255, 255, 9, 255, 255), (9, 8, 7, 6, 5)]
)
def test_one_lost_byte_loses_that_message_only(lost: int, p: P) -> None:
    msgs = [p] * 4 + [(30, 31, 32, 33, 34)] + [p] * 4
    plans = [BurstPlan(m) for m in msgs]
    plans[2] = BurstPlan(p, lost=[lost])
    frames = feed_all(build_reads(plans)[0])
    expect = msgs[:2] + msgs[3:]
    assert values(frames) == expect
    after = frames[2]
    assert after.missed == 1


@pytest.mark.parametrize("idx", range(BURST_SIZE))
def test_one_flipped_byte_loses_that_message_only(idx: int) -> None:
    msgs = [(1, 2, 3, 4, 5)] * 2 + [(255, 1, 255, 3, 255)] * 3 + [(7, 7, 7, 7, 7)] * 3
    plans = [BurstPlan(m) for m in msgs]
    plans[3] = BurstPlan(msgs[3], flips=[(idx, 0x10)])
    frames = feed_all(build_reads(plans)[0])
    assert values(frames) == msgs[:3] + msgs[4:]


def test_stall_delivers_60_ms_at_once_without_loss() -> None:
    msgs = [(i, 255, i, 255, i) for i in range(20)]
    plans = [BurstPlan(m) for m in msgs]
    plans[5] = BurstPlan(msgs[5], stall_after_s=0.06)
    reads, _ = build_reads(plans)
    assert max(len(d) for _, d in reads) >= 5 * BURST_SIZE
    assert values(feed_all(reads)) == msgs


def test_counters() -> None:
    plans = [BurstPlan(m) for m in MSGS * 2]
    plans[3] = BurstPlan(MSGS[3], flips=[(8, 1)])
    reads, _ = build_reads(plans)
    f = GloveFramer()
    frames = feed_all(reads, framer=f)
    c = f.counters.as_dict()
    assert c["frames"] == len(frames) == 7
    assert c["bytes_in"] == 8 * BURST_SIZE
    assert c["rejected_pairs"] >= 1
    assert c["missed"] == 1
    assert c["bytes_discarded"] == BURST_SIZE


def test_reset_forgets_phase() -> None:
    f = GloveFramer()
    feed_all(clean_reads(MSGS), framer=f)
    assert f.locked
    f.reset()
    assert not f.locked
    assert values(feed_all(clean_reads(MSGS), framer=f)) == MSGS


# -- hypothesis properties ----------------------------------------------------------

pressure = st.one_of(st.sampled_from([0, 1, 254, 255]), st.integers(0, 255))
message = st.tuples(pressure, pressure, pressure, pressure, pressure)


@st.composite
def faulty_plan(draw: st.DrawFn, p: P) -> BurstPlan:
    kind = draw(st.sampled_from(["none", "none", "none", "lost", "flip", "lost2"]))
    lost: list[int] = []
    flips: list[tuple[int, int]] = []
    if kind == "lost":
        lost = [draw(st.integers(0, BURST_SIZE - 1))]
    elif kind == "lost2":
        lost = draw(st.lists(st.integers(0, BURST_SIZE - 1), min_size=2, max_size=5, unique=True))
    elif kind == "flip":
        flips = [(draw(st.integers(0, BURST_SIZE - 1)), 1 << draw(st.integers(0, 7)))]
    splits = draw(st.lists(st.integers(1, BURST_SIZE - 1), max_size=3))
    stall = draw(st.sampled_from([0.0] * 8 + [0.006, 0.03, 0.06]))
    garbage = draw(st.sampled_from([b""] * 6 + [b"\xff", b"\x00\xff", b"\xff\xff\x05"]))
    return BurstPlan(
        p, lost=lost, flips=flips, splits=splits, stall_after_s=stall, garbage_after=garbage
    )


def _sent_within(frame_t: float, sent: list[float], msgs: list[P], horizon: float = 0.2) -> set[P]:
    return {m for m, t in zip(msgs, sent, strict=True) if frame_t - horizon <= t <= frame_t}


@settings(suppress_health_check=[HealthCheck.too_slow])
@given(st.data(), st.lists(message, min_size=1, max_size=40), st.integers(0, BURST_SIZE - 1))
def test_property_never_a_frame_that_was_not_sent(
    data: st.DataObject, msgs: list[P], start: int
) -> None:
    """Lost bytes or added garbage, with flips, splits and stalls, in any combination.

    Excluded are the corruptions that forge an intact-looking stream and so defeat
    any framer (docs/glove-framing.md): both copies corrupted alike (here one flip
    per burst), and an added byte next to a lost or flipped one where a host stall
    merged the reads (here garbage never shares an example with losses or flips)."""
    plans = [data.draw(faulty_plan(m)) for m in msgs]
    if data.draw(st.booleans(), label="garbage instead of losses and flips"):
        for p in plans:
            p.lost, p.flips, p.intact = [], [], True
    else:
        for p in plans:
            p.garbage_after = b""
    note(f"faults: {[(k, p) for k, p in enumerate(plans) if p != BurstPlan(p.pressures)]}")
    reads, sent = build_reads(plans)
    t0, d0 = reads[0]
    reads[0] = (t0, d0[start:])
    for fr in feed_all(reads):
        assert fr.time is not None
        assert fr.pressures in _sent_within(fr.time, sent, msgs), fr


@settings()
@given(st.lists(message, min_size=1, max_size=40), st.data())
def test_property_clean_input_any_chunking_every_message_once(
    msgs: list[P], data: st.DataObject
) -> None:
    plans = [
        BurstPlan(m, splits=data.draw(st.lists(st.integers(1, BURST_SIZE - 1), max_size=4)))
        for m in msgs
    ]
    reads, _ = build_reads(plans)
    assert values(feed_all(reads)) == msgs
    # Without timing: any chunking of the same bytes, ending on a message with no
    # 255 so that no rival phase can outlast the true one.
    stream = b"".join(d for _, d in reads) + encode_burst((0, 0, 0, 0, 0))
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=8)))
    chunks = [stream[a:b] for a, b in zip([0, *cuts], [*cuts, len(stream)], strict=True)]
    got = values(feed_all([(0.0, c) for c in chunks], timed=False))
    assert got == [*msgs, (0, 0, 0, 0, 0)]


@settings()
@given(st.binary(max_size=300), st.lists(st.integers(0, 300), max_size=10), st.booleans())
def test_property_arbitrary_bytes_never_crash(blob: bytes, cuts: list[int], timed: bool) -> None:
    f = GloveFramer()
    pts = sorted({min(c, len(blob)) for c in cuts})
    for k, (a, b) in enumerate(zip([0, *pts], [*pts, len(blob)], strict=True)):
        for fr in f.feed(blob[a:b], k * 0.003 if timed else None):
            assert len(fr.pressures) == 5
    f.flush()
    assert f.counters.bytes_in == len(blob)


# -- statistical targets on the link model (deterministic seeds) -------------------


def _realistic(n: int, seed: int) -> list[P]:
    rng = random.Random(seed)
    p = [rng.randrange(40) for _ in range(5)]
    out: list[P] = []
    for _ in range(n):
        for k in range(5):
            p[k] = min(255, max(0, p[k] + rng.randint(-6, 8 if rng.random() < 0.5 else -2)))
            if rng.random() < 0.01:
                p[k] = 255 if p[k] > 128 else 0
        out.append((p[0], p[1], p[2], p[3], p[4]))
    return out


def _score(link: object, timed: bool = True) -> tuple[int, float]:
    assert hasattr(link, "reads")
    reads = link.reads
    f = GloveFramer()
    frames: list[tuple[tuple[int, ...], float]] = []
    for t, d in reads:
        frames += [(fr.pressures, t) for fr in f.feed(d, t if timed else None)]
    s = score_frames(frames, link.messages)  # type: ignore[attr-defined]
    return s.false_frames, s.recall


@pytest.mark.parametrize("seed", range(4))
def test_mild_faults_zero_false_frames_and_recall_99(seed: int) -> None:
    link = simulate_link(_realistic(1500, seed), faults=LinkFaults.mild(), seed=seed)
    false, recall = _score(link)
    assert false == 0
    assert recall >= 0.99


@pytest.mark.parametrize("seed", range(4))
def test_harsh_faults_zero_false_frames_and_recall_95(seed: int) -> None:
    link = simulate_link(
        _realistic(1500, seed), faults=LinkFaults.harsh(), seed=seed, start_offset=seed
    )
    false, recall = _score(link)
    assert false == 0
    assert recall >= 0.95


# -- the sample captures ------------------------------------------------------------


@pytest.mark.parametrize("name", ["glove-clean", "glove-faults"])
def test_sample_captures(samples_dir: Path, name: str) -> None:
    truth = json.loads((samples_dir / f"{name}.truth.json").read_text())["messages"]
    messages = [SentMessage(m["k"], m["t_sent"], tuple(m["pressure"]), m["intact"]) for m in truth]
    f = GloveFramer()
    frames: list[tuple[tuple[int, ...], float]] = []
    for rec in open_capture(samples_dir / f"{name}.pcap"):
        frames += [(fr.pressures, rec.t) for fr in f.feed(rec.data, rec.t)]
    s = score_frames(frames, messages)
    assert s.false_frames == 0
    assert s.duplicates == 0
    assert s.recall >= 0.99
