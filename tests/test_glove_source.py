"""GloveSource: the replay source over the shared sample captures, and the factory."""

from __future__ import annotations

import asyncio
import json
import sys
import types
from collections.abc import Coroutine
from pathlib import Path
from typing import Any

import pytest
from conftest import WAIT_S, async_wait_until

from hrc.capture import LINKTYPE_USER0, LINKTYPE_USER1, CaptureRecord, PcapngWriter, PcapWriter
from hrc.glove.ble_link import BleGloveLink
from hrc.glove.config import BleLinkConfig, ReplayConfig, SerialLinkConfig
from hrc.glove.link_model import SentMessage, simulate_link
from hrc.glove.message import GloveFrame
from hrc.glove.scoring import score_frames
from hrc.glove.script import capture_frames, grab_release, random_walk
from hrc.glove.serial_link import SerialGloveLink
from hrc.glove.source import GloveSource, ReplayGloveSource, open_glove_source

EPOCH_NS = 1_700_000_000_000_000_000


def run(coro: Coroutine[Any, Any, Any], timeout: float = 2 * WAIT_S) -> Any:
    return asyncio.run(asyncio.wait_for(coro, timeout))


def replay(path: Path, **kwargs: Any) -> tuple[list[GloveFrame], ReplayGloveSource]:
    frames: list[GloveFrame] = []
    source = ReplayGloveSource(path, frames.append, **kwargs)
    run(source.run())
    return frames, source


def truth(path: Path) -> list[SentMessage]:
    doc = json.loads(path.with_suffix(".truth.json").read_text())
    return [
        SentMessage(m["k"], m["t_sent"], tuple(m["pressure"]), m["intact"]) for m in doc["messages"]
    ]


def write_capture(path: Path, reads: list[tuple[float, bytes]]) -> None:
    with PcapWriter(path, LINKTYPE_USER0) as w:
        for t, data in reads:
            w.write((EPOCH_NS + round(t * 1e9), data))


class VirtualClock:
    """The replay's clock (``hrc.capture.replay``) with sleeps that take no real time:
    how long a replay waits is then exact, on any machine."""

    def __init__(self) -> None:
        self.now = 1000.0
        self.sleeps: list[float] = []

    def time(self) -> float:
        return self.now

    async def sleep(self, delay: float) -> None:
        self.sleeps.append(delay)
        self.now += max(0.0, delay)
        await asyncio.sleep(0)


@pytest.fixture
def clock(monkeypatch: pytest.MonkeyPatch) -> VirtualClock:
    c = VirtualClock()
    shim = types.SimpleNamespace(get_running_loop=lambda: c, sleep=c.sleep)
    monkeypatch.setattr(sys.modules["hrc.capture.replay"], "asyncio", shim)
    return c


def timed(frames: list[GloveFrame]) -> list[tuple[tuple[int, ...], float]]:
    out: list[tuple[tuple[int, ...], float]] = []
    for f in frames:
        assert f.time is not None
        out.append((f.pressures, f.time))
    return out


@pytest.mark.parametrize(
    ("name", "min_frames"), [("glove-clean.pcap", 581), ("glove-faults.pcap", 570)]
)
def test_replay_of_the_shared_samples_as_fast_as_possible(
    samples_dir: Path, name: str, min_frames: int, clock: VirtualClock
) -> None:
    path = samples_dir / name
    frames, source = replay(path, realtime=False)
    assert clock.sleeps == []  # ~7 s of recording, not replayed at pace: never waited
    assert len(frames) >= min_frames
    score = score_frames(timed(frames), truth(path))
    assert score.false_frames == 0
    assert score.duplicates == 0
    c = source.counters
    assert c["frames"] == len(frames)
    assert c["records"] > 0
    assert c["bytes"] == c["bytes_in"]
    # The same framer code path as decoding the file directly.
    assert frames == capture_frames(path)


def test_replay_at_recorded_timing_with_speed(tmp_path: Path, clock: VirtualClock) -> None:
    sent = grab_release(30, seed=3)  # ~0.35 s recorded
    link = simulate_link(sent, seed=1)
    path = tmp_path / "glove.pcap"
    write_capture(path, link.reads)
    recorded = link.reads[-1][0] - link.reads[0][0]
    t = clock.now
    frames, _ = replay(path, realtime=True, speed=2.0)
    assert [f.pressures for f in frames] == sent
    # The last read is released half the recorded time after the first (pcap stamps
    # are whole microseconds: a microsecond's slack).
    assert clock.now - t == pytest.approx(recorded / 2, abs=1e-6)
    assert len(clock.sleeps) == len(link.reads) - 1


def test_stop_ends_a_replay_early(tmp_path: Path) -> None:
    link = simulate_link(random_walk(400, seed=2), seed=2)  # ~4.6 s recorded
    path = tmp_path / "long.pcap"
    write_capture(path, link.reads)

    async def main() -> tuple[list[GloveFrame], int]:
        frames: list[GloveFrame] = []
        source = ReplayGloveSource(path, frames.append)
        task = asyncio.create_task(source.run())
        await async_wait_until(lambda: len(frames) >= 10, what="10 frames")
        n = len(frames)
        source.stop()
        await asyncio.wait_for(task, WAIT_S)
        return frames, n

    frames, at_stop = run(main())
    # It ended at the next record: no frame after the stop (nor the final flush) ...
    assert len(frames) == at_stop
    assert 0 < len(frames) < 400  # ... long before the recording's end


def test_replay_skips_other_link_types(tmp_path: Path) -> None:
    sent = random_walk(50, seed=4)
    link = simulate_link(sent, seed=4)
    path = tmp_path / "mixed.pcapng"
    with PcapngWriter(path, (LINKTYPE_USER0, LINKTYPE_USER1)) as w:
        for t, data in link.reads:
            t_ns = EPOCH_NS + round(t * 1e9)
            w.write(CaptureRecord(t_ns, LINKTYPE_USER1, b"\x81\xa1k\x01"))
            w.write((t_ns, data))
    frames, source = replay(path, realtime=False)
    assert [f.pressures for f in frames] == sent
    assert source.counters["skipped_records"] == source.counters["records"] == len(link.reads)


def test_open_glove_source_dispatches_on_kind(tmp_path: Path) -> None:
    def sink(frame: GloveFrame) -> None:
        pass

    serial = open_glove_source(SerialLinkConfig("/dev/ttyUSB0"), sink)
    ble = open_glove_source(BleLinkConfig("180f", "2a19", name="glove"), sink)
    rep = open_glove_source(ReplayConfig(str(tmp_path / "x.pcap"), realtime=False), sink)
    assert isinstance(serial, SerialGloveLink)
    assert isinstance(ble, BleGloveLink)
    assert isinstance(rep, ReplayGloveSource)
    assert rep.realtime is False
    assert all(isinstance(s, GloveSource) for s in (serial, ble, rep))
    assert [SerialLinkConfig("p").kind, BleLinkConfig("s", "c", name="n").kind] == ["serial", "ble"]
    assert all(isinstance(s.counters, dict) for s in (serial, ble, rep))
    with pytest.raises(ValueError, match="unknown glove source"):
        open_glove_source(object(), sink)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="speed"):
        ReplayConfig("x.pcap", speed=0.0)
