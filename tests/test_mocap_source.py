"""The mocap facade: the shared pipeline, the sim source live, replay, retries, dispatch."""

from __future__ import annotations

import ast
import asyncio
import functools
import io
import sys
import time
import types
from collections.abc import Callable, Coroutine
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import WAIT_S, async_wait_until

from hrc.capture import (
    LINKTYPE_USER0,
    LINKTYPE_USER1,
    CaptureRecord,
    PcapngWriter,
    PcapWriter,
    open_capture,
)
from hrc.errors import TransportError
from hrc.mocap.config import (
    NoMocapConfig,
    OcclusionConfig,
    ReplayMocapConfig,
    SimMocapConfig,
    ViconMocapConfig,
)
from hrc.mocap.occlusion import HoldFiller
from hrc.mocap.record import decode_mocap_record, encode_mocap_record
from hrc.mocap.replay import ReplayMocapSource
from hrc.mocap.sample import MarkerObservation, MocapSample
from hrc.mocap.sim import SIM_TABLE, GestureSchedule, SimHand, SimMocapSource
from hrc.mocap.source import MocapPipeline, MocapSource, apply_pipeline, open_mocap_source
from hrc.mocap.table import TableFrame
from hrc.mocap.vicon import ViconMocapSource
from hrc.wire.constants import MarkerState

SOURCE = Path(__file__).resolve().parents[1] / "hrc" / "mocap" / "source.py"


def aio(fn: Callable[..., Coroutine[Any, Any, None]]) -> Callable[..., None]:
    """Run an async test on a fresh loop, with a timeout (as tests/test_glove_source.py does)."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> None:
        asyncio.run(asyncio.wait_for(fn(*args, **kwargs), 2 * WAIT_S))

    return wrapper


def _obs(
    frame: int, visible: tuple[bool, ...] = (True,) * 5, table: bool = True
) -> MarkerObservation:
    hand = SimHand(GestureSchedule.generate(0, 5.0), noise_mm=0.0, occlusion_rate_hz=0.0)
    o = hand.observation(frame / 100, frame)
    world = np.where(np.array(visible)[:, None], o.world, 0.0)
    return MarkerObservation(o.t_ns, frame, world, visible, o.table_markers if table else None)


def test_pipeline_calibrates_from_table_markers() -> None:
    p = MocapPipeline(None, OcclusionConfig())
    assert p.process(_obs(1, table=False)) is None  # nothing to calibrate from yet
    sample = p.process(_obs(2))
    assert sample is not None and p.table is not None
    hand = SimHand(GestureSchedule.generate(0, 5.0), noise_mm=0.0, occlusion_rate_hz=0.0)
    np.testing.assert_allclose(sample.positions_mm(), hand.truth_table(0.02), atol=1e-3)
    assert sample.states == (MarkerState.SEEN,) * 5


def test_pipeline_reports_a_bad_table() -> None:
    p = MocapPipeline(None, OcclusionConfig())
    o = _obs(1)
    assert o.table_markers is not None
    bad = MarkerObservation(o.t_ns, 1, o.world, o.visible, o.table_markers[[0, 2, 1, 3]])
    assert p.process(bad) is None
    assert p.table_error is not None and "not in order" in p.table_error


def test_apply_pipeline_maps_and_fills() -> None:
    filler = HoldFiller()
    first = apply_pipeline(_obs(1), SIM_TABLE, filler)
    second = apply_pipeline(_obs(2, (False, True, True, True, True)), SIM_TABLE, filler)
    assert second.states[0] is MarkerState.EXTRAPOLATED
    assert second.positions[:3] == first.positions[:3]


@aio
async def test_sim_source_streams_at_rate() -> None:
    got: list[MocapSample] = []
    cfg = SimMocapConfig(rate_hz=200.0, occlusion_rate_hz=5.0)
    period = 1.0 / cfg.rate_hz
    source = SimMocapSource(cfg, on_sample=got.append)
    t0 = time.monotonic()
    task = asyncio.create_task(source.run())
    await async_wait_until(lambda: len(got) >= 120, what="120 samples")
    rate = source.rate_hz
    source.stop()
    await asyncio.wait_for(task, WAIT_S)
    c = source.counters
    assert c["samples"] == len(got) >= 120
    assert c["frames"] == c["samples"]  # calibrated from the first frame
    assert rate > 0
    assert source.latest is got[-1]
    frames = [s.frame for s in got]
    # Frames late for their deadline are skipped and counted, never burst out ...
    assert frames == sorted(frames) and frames[-1] - frames[0] + 1 == len(frames) + c["dropped"]
    # ... and no frame comes before its deadline: frame k is due k - 1 periods after
    # the start (a 1 ms slack for the loop's timer resolution).
    assert all(s.t_ns / 1e9 >= t0 + (s.frame - 1) * period - 1e-3 for s in got)
    assert source.table is not None  # calibrated: samples are in the table frame
    np.testing.assert_allclose(source.table.matrix, SIM_TABLE.matrix, atol=5e-3)
    assert c["occluded_markers"] > 0 and c["extrapolated_markers"] > 0
    assert [s.t_ns for s in got] == sorted(s.t_ns for s in got)


@aio
async def test_open_mocap_source_dispatch(tmp_path: Path) -> None:
    occ = OcclusionConfig()
    assert open_mocap_source(NoMocapConfig(), table=None, occlusion=occ) is None
    sim = open_mocap_source(SimMocapConfig(), table=SIM_TABLE, occlusion=occ)
    assert isinstance(sim, SimMocapSource) and sim.table == SIM_TABLE
    vicon = open_mocap_source(ViconMocapConfig(), table=None, occlusion=occ)
    assert isinstance(vicon, ViconMocapSource)
    replay = open_mocap_source(
        ReplayMocapConfig(str(tmp_path / "x.pcap")), table=None, occlusion=occ
    )
    assert isinstance(replay, ReplayMocapSource)
    with pytest.raises(ValueError, match="unknown mocap source kind"):
        open_mocap_source(object(), table=None, occlusion=occ)  # type: ignore[arg-type]


def test_source_module_does_not_import_backends() -> None:
    tree = ast.parse(SOURCE.read_text(encoding="utf-8"))
    imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module} | {
        a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names
    }
    assert not imported & {"hrc.mocap.sim", "hrc.mocap.vicon", "hrc.mocap.replay"}


class _Flaky(MocapSource):
    """Fails twice, then streams three frames and ends."""

    name = "flaky"

    def __init__(self) -> None:
        super().__init__(table=SIM_TABLE, backoff_initial_s=0.01, backoff_max_s=0.02)
        self.attempts = 0

    async def _stream(self) -> None:
        self.attempts += 1
        if self.attempts <= 2:
            raise TransportError(f"server not up (attempt {self.attempts})")
        self._connected()
        for k in range(3):
            self._observe(_obs(k + 1))


@aio
async def test_failures_are_retried_with_backoff() -> None:
    src = _Flaky()
    await asyncio.wait_for(src.run(), WAIT_S)
    c = src.counters
    assert (c["reconnects"], c["errors"], c["connects"], c["samples"]) == (2, 2, 1, 3)
    assert src.last_error == "server not up (attempt 2)"


@aio
async def test_stop_interrupts_the_backoff() -> None:
    class Down(MocapSource):
        async def _stream(self) -> None:
            raise TransportError("down")

    src = Down(backoff_initial_s=3600.0, backoff_max_s=3600.0)
    task = asyncio.create_task(src.run())
    # Counted just before the hour-long backoff starts.
    await async_wait_until(lambda: src.counters["reconnects"] == 1, what="the first retry")
    src.stop()
    await asyncio.wait_for(task, WAIT_S)  # far less than the hour it was waiting
    assert src.counters["reconnects"] == 1


def test_frame_gaps_count_as_dropped() -> None:
    src = _Flaky()
    for f in (10, 11, 14, 15, 3, 4):  # 12, 13 missing; going back restarts counting
        src._observe(_obs(f))
    assert src.counters["dropped"] == 2


# -- replay --------------------------------------------------------------------------


def _capture(n: int = 20, *, raw: bool = False, ng: bool = True) -> io.BytesIO:
    hand = SimHand(GestureSchedule.generate(1, 5.0), 1, occlusion_rate_hz=3.0)
    pipe = MocapPipeline(None, OcclusionConfig())
    buf = io.BytesIO()
    writer = PcapngWriter(buf) if ng else PcapWriter(buf, LINKTYPE_USER1)
    with writer as w:
        for k in range(n):
            obs = hand.observation(k / 100, k + 1, t_ns=1_000_000_000 + k * 10_000_000)
            sample = pipe.process(obs)
            assert sample is not None
            w.write(
                CaptureRecord(
                    obs.t_ns, LINKTYPE_USER1, encode_mocap_record(sample, obs if raw else None)
                )
            )
            if ng:
                w.write(CaptureRecord(obs.t_ns, LINKTYPE_USER0, b"\xff\x01\x02\x03\x04\x05"))
        if ng:
            w.write(CaptureRecord(2_000_000_000, LINKTYPE_USER1, b"\xc1garbage"))
    buf.seek(0)
    return buf


def _recorded(buf: io.BytesIO) -> list[MocapSample]:
    buf.seek(0)
    out = [
        decode_mocap_record(r.data)
        for r in open_capture(buf)
        if r.linktype == LINKTYPE_USER1 and r.data[:1] != b"\xc1"
    ]
    buf.seek(0)
    return out


@aio
async def test_replay_as_fast_as_possible(tmp_path: Path) -> None:
    path = tmp_path / "session.pcapng"
    buf = _capture()
    path.write_bytes(buf.getvalue())
    got: list[MocapSample] = []
    src = ReplayMocapSource(ReplayMocapConfig(str(path), realtime=False), on_sample=got.append)
    await asyncio.wait_for(src.run(), WAIT_S)
    assert got == _recorded(buf)  # exactly as recorded, times included
    c = src.counters
    assert (c["records"], c["skipped_records"], c["bad_records"]) == (21, 20, 1)
    assert src.last_error is not None and "bad_msgpack" in src.last_error


class _VirtualClock:
    """The replay's clock, with sleeps that take no real time: timing is exact."""

    def __init__(self) -> None:
        self.now = 1000.0
        self.sleeps: list[float] = []

    def time(self) -> float:
        return self.now

    def monotonic_ns(self) -> int:
        return round(self.now * 1e9)

    async def sleep(self, delay: float) -> None:
        self.sleeps.append(delay)
        self.now += max(0.0, delay)
        await asyncio.sleep(0)


@aio
async def test_replay_at_recorded_timing_restamps(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # The replay's deadlines (hrc.capture.replay) and restamps (hrc.mocap.replay)
    # on a virtual clock: at speed 2 the 90 ms recorded take exactly 45 ms, on any machine.
    clock = _VirtualClock()
    monkeypatch.setattr(
        sys.modules["hrc.capture.replay"],
        "asyncio",
        types.SimpleNamespace(get_running_loop=lambda: clock, sleep=clock.sleep),
    )
    monkeypatch.setattr(
        sys.modules["hrc.mocap.replay"],
        "time",
        types.SimpleNamespace(monotonic_ns=clock.monotonic_ns),
    )
    path = tmp_path / "session.pcap"
    buf = _capture(10, ng=False)
    path.write_bytes(buf.getvalue())
    got: list[MocapSample] = []
    src = ReplayMocapSource(ReplayMocapConfig(str(path), speed=2.0), on_sample=got.append)
    t0 = clock.now
    await asyncio.wait_for(src.run(), WAIT_S)
    assert clock.now - t0 == pytest.approx(0.09 / 2, abs=1e-9)
    assert len(clock.sleeps) == 9  # one before every record but the first
    recorded = _recorded(buf)
    assert [s.positions for s in got] == [s.positions for s in recorded]
    # Restamped with this host's clock at release, 10 ms recorded apart at speed 2.
    assert got[0].t_ns == clock.monotonic_ns() - 45_000_000 != recorded[0].t_ns
    gaps = np.diff([s.t_ns for s in got]) / 1e9
    np.testing.assert_allclose(gaps, 0.005, atol=1e-6)


@aio
async def test_replay_refill_runs_the_pipeline_again(tmp_path: Path) -> None:
    path = tmp_path / "raw.pcapng"
    buf = _capture(30, raw=True)
    path.write_bytes(buf.getvalue())
    same: list[MocapSample] = []
    src = ReplayMocapSource(
        ReplayMocapConfig(str(path), realtime=False, refill=True), on_sample=same.append
    )
    await src.run()
    assert same == _recorded(buf)  # same table calibration and filler: the same samples
    held: list[MocapSample] = []
    other = ReplayMocapSource(
        ReplayMocapConfig(str(path), realtime=False, refill=True),
        table=TableFrame.identity(),
        on_sample=held.append,
    )
    await other.run()
    assert held[0].positions != same[0].positions  # world frame now
    assert held[0].states == same[0].states


@aio
async def test_replay_truncated_capture_ends_with_error(tmp_path: Path) -> None:
    path = tmp_path / "cut.pcapng"
    path.write_bytes(_capture().getvalue()[:-30])
    src = ReplayMocapSource(ReplayMocapConfig(str(path), realtime=False))
    await asyncio.wait_for(src.run(), WAIT_S)
    assert src.counters["samples"] == 20
    assert src.last_error is not None and src.last_error.startswith("capture")
