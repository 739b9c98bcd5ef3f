"""Replay at recorded timing: deterministic with a fake clock, plus one real asyncio run."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator

import pytest

from hrc.capture import LINKTYPE_USER0, CaptureRecord, RecordSync, areplay

EPOCH_NS = 1_700_000_000_000_000_000
START = 100.0


class FakeTime:
    """A clock that only moves when slept on (by ``lag`` more than asked) or told to."""

    def __init__(self, lag: float = 0.0) -> None:
        self.now = START
        self.lag = lag
        self.sleeps: list[float] = []

    def clock(self) -> float:
        return self.now

    def sleep(self, dt: float) -> None:
        assert dt > 0
        self.sleeps.append(dt)
        self.now += dt + self.lag


def records_at(*offsets_ms: float) -> list[CaptureRecord]:
    return [
        CaptureRecord(EPOCH_NS + round(ms * 1e6), LINKTYPE_USER0, bytes([k]))
        for k, ms in enumerate(offsets_ms)
    ]


def release_times(sync: RecordSync, fake: FakeTime) -> list[float]:
    return [fake.now for _ in sync]


def sync(
    records: list[CaptureRecord],
    fake: FakeTime,
    *,
    realtime: bool = True,
    speed: float = 1.0,
    skip_gaps_s: float | None = None,
) -> RecordSync:
    return RecordSync(
        records,
        realtime=realtime,
        speed=speed,
        skip_gaps_s=skip_gaps_s,
        clock=fake.clock,
        sleep=fake.sleep,
    )


def test_sleeps_until_each_recorded_offset() -> None:
    fake = FakeTime()
    records = records_at(0, 10, 25, 25, 40)
    out = []
    times = []
    for r in sync(records, fake):
        out.append(r)
        times.append(fake.now)
    assert out == records
    assert times == pytest.approx([START + s for s in (0, 0.010, 0.025, 0.025, 0.040)])
    # No sleep for the first record, nor for one stamped like its predecessor.
    assert fake.sleeps == pytest.approx([0.010, 0.015, 0.015])


def test_deadlines_are_absolute_when_sleep_oversleeps() -> None:
    fake = FakeTime(lag=0.003)
    times = release_times(sync(records_at(0, 10, 20, 30, 40), fake), fake)
    # Each release is 3 ms late, never more: the lateness does not accumulate.
    assert times == pytest.approx(
        [START, START + 0.013, START + 0.023, START + 0.033, START + 0.043]
    )
    assert fake.sleeps == pytest.approx([0.010, 0.007, 0.007, 0.007])


def test_a_slow_consumer_catches_up_without_shifting_later_records() -> None:
    fake = FakeTime()
    times = []
    for r in sync(records_at(0, 10, 20, 30), fake):
        times.append(fake.now)
        if r.data == b"\x01":
            fake.now += 0.025  # the consumer is busy past the next deadline
    assert times == pytest.approx([START, START + 0.010, START + 0.035, START + 0.035])
    assert fake.sleeps == pytest.approx([0.010])


def test_speed_scales_every_interval() -> None:
    fake = FakeTime()
    times = release_times(sync(records_at(0, 100, 300), fake, speed=4.0), fake)
    assert times == pytest.approx([START, START + 0.025, START + 0.075])


def test_skip_gaps_caps_silences_in_recorded_seconds() -> None:
    fake = FakeTime()
    records = records_at(0, 1000, 11_000, 12_000, 100_000)
    times = release_times(sync(records, fake, skip_gaps_s=2.0), fake)
    assert times == pytest.approx([START + s for s in (0, 1, 3, 4, 6)])

    fake = FakeTime()
    times = release_times(sync(records, fake, skip_gaps_s=2.0, speed=2.0), fake)
    assert times == pytest.approx([START + s for s in (0, 0.5, 1.5, 2, 3)])


def test_nanosecond_offsets_survive_epoch_timestamps() -> None:
    # At epoch scale a float second cannot hold 1 µs steps exactly; the offsets must be ints.
    fake = FakeTime()
    records = [CaptureRecord(EPOCH_NS + k * 1000, LINKTYPE_USER0, b"") for k in range(4)]
    release_times(sync(records, fake), fake)
    assert fake.sleeps == pytest.approx([1e-6] * 3, rel=1e-6)


def test_out_of_order_records_are_released_at_once() -> None:
    fake = FakeTime()
    times = release_times(sync(records_at(0, 50, 20, 60), fake), fake)
    assert times == pytest.approx([START, START + 0.05, START + 0.05, START + 0.06])


def test_not_realtime_never_sleeps() -> None:
    fake = FakeTime()
    records = records_at(0, 1000, 5000)
    assert list(sync(records, fake, realtime=False)) == records
    assert fake.sleeps == []


def test_each_iteration_starts_a_new_schedule() -> None:
    fake = FakeTime()
    replay = sync(records_at(0, 10), fake)
    list(replay)
    fake.now += 5.0
    assert release_times(replay, fake) == pytest.approx([START + 5.010, START + 5.020])


@pytest.mark.parametrize(
    "kw",
    [
        {"speed": 0.0},
        {"speed": -1.0},
        {"speed": float("inf")},
        {"speed": float("nan")},
        {"skip_gaps_s": -1.0},
        {"skip_gaps_s": float("nan")},
    ],
)
def test_bad_parameters(kw: dict[str, float]) -> None:
    with pytest.raises(ValueError):
        RecordSync([], **kw)  # type: ignore[arg-type]

    async def first() -> None:
        async for _ in areplay([], **kw):  # type: ignore[arg-type]
            pass

    with pytest.raises(ValueError):
        asyncio.run(first())


def test_areplay_real_time_keeps_order_and_completeness() -> None:
    records = records_at(*(5 * k for k in range(10)))

    async def collect() -> list[CaptureRecord]:
        return [r async for r in areplay(records)]

    # Timing is not asserted: shared machines are noisy.
    assert asyncio.run(collect()) == records


def test_areplay_accepts_async_sources_and_fast_mode() -> None:
    records = records_at(0, 60_000, 120_000)

    async def source() -> AsyncIterator[CaptureRecord]:
        for r in records:
            yield r

    async def collect() -> list[CaptureRecord]:
        fast = [r async for r in areplay(source(), realtime=False)]
        capped = [r async for r in areplay(records, skip_gaps_s=0.001, speed=10.0)]
        return fast + capped

    assert asyncio.run(collect()) == records + records
