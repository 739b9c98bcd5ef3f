"""SerialGloveLink against the glove emulator through a real pty.

The link and the emulator share one event loop here, as pyserial-asyncio-fast
reads the pty slave like any serial port. Nothing here depends on how fast the
machine is: tests wait on what the link counts, and the reconnection policy is
checked on the delays it chose (``RecordingReconnect``), not on the wall clock.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Coroutine
from pathlib import Path
from typing import Any, ClassVar

import pytest
from conftest import async_wait_until

import hrc.glove.serial_link as serial_link_module
from hrc.capture import LINKTYPE_USER0, PcapReader
from hrc.errors import TransportError
from hrc.glove.config import SerialLinkConfig
from hrc.glove.emulator import GloveEmulator
from hrc.glove.link_model import LinkFaults
from hrc.glove.message import GloveFrame, encode_burst
from hrc.glove.scoring import score_frames
from hrc.glove.script import capture_frames, grab_release, random_walk, sweep_all_values
from hrc.glove.serial_link import SerialGloveLink
from hrc.glove.source import Reconnect


def run(coro: Coroutine[Any, Any, Any], timeout: float = 60.0) -> Any:
    return asyncio.run(asyncio.wait_for(coro, timeout))


def timed(frames: list[GloveFrame]) -> list[tuple[tuple[int, ...], float]]:
    out: list[tuple[tuple[int, ...], float]] = []
    for f in frames:
        assert f.time is not None
        out.append((f.pressures, f.time))
    return out


class RecordingReconnect(Reconnect):
    """The link's backoff, recording what it decided: every delay it slept (or began
    to), every failure that did not give up (with the time since the last success,
    read before the check), and an event set while it waits."""

    made: ClassVar[list[RecordingReconnect]] = []

    def __init__(self, initial_s: float, max_s: float, give_up_after_s: float | None) -> None:
        super().__init__(initial_s, max_s, give_up_after_s)
        self.delays: list[float] = []
        self.kept_trying: list[float] = []
        self.waiting = asyncio.Event()
        self.stopped_waits = 0
        RecordingReconnect.made.append(self)

    def failed(self, what: str) -> None:
        since_ok = time.monotonic() - self._t_ok
        super().failed(what)
        self.kept_trying.append(since_ok)

    async def wait(self, stopping: asyncio.Event) -> None:
        self.delays.append(self.delay_s)
        self.waiting.set()
        try:
            await super().wait(stopping)
        finally:
            self.waiting.clear()
        self.stopped_waits += stopping.is_set()


@pytest.fixture
def recorder(monkeypatch: pytest.MonkeyPatch) -> type[RecordingReconnect]:
    RecordingReconnect.made = []
    monkeypatch.setattr(serial_link_module, "Reconnect", RecordingReconnect)
    return RecordingReconnect


async def stream(
    emu: GloveEmulator, config: SerialLinkConfig
) -> tuple[list[GloveFrame], SerialGloveLink]:
    """Run a link until the emulator's script has been sent and read."""
    frames: list[GloveFrame] = []
    link = SerialGloveLink(config, frames.append)
    task = asyncio.create_task(link.run())
    try:
        await emu.wait_finished()
        await async_wait_until(
            lambda: link.counters["bytes"] >= emu.counters["bytes_written"], what="every byte read"
        )
        # Ordering, not a wait: the link's silence tick is due silence_s (4 ms) after
        # the last read, and the loop runs timers in deadline order, so it has run
        # (releasing a frame held for more evidence) before this sleep returns.
        await asyncio.sleep(0.05)
    finally:
        link.stop()
        await asyncio.wait_for(task, 30)
    return frames, link


def test_every_value_arrives_once_in_order_and_the_capture_matches(tmp_path: Path) -> None:
    script = sweep_all_values()
    cap = tmp_path / "glove.pcap"

    async def main() -> tuple[list[GloveFrame], SerialGloveLink]:
        async with GloveEmulator(script) as emu:
            return await stream(emu, SerialLinkConfig(emu.path, capture_path=str(cap)))

    wall_before = time.time_ns()
    frames, link = run(main())
    assert [f.pressures for f in frames] == script
    assert [f.resync for f in frames] == [True] + [False] * (len(script) - 1)
    assert all(f.missed == 0 for f in frames)
    c = link.counters
    assert (c["opens"], c["open_failures"], c["disconnects"]) == (1, 0, 0)
    assert c["bytes"] == c["bytes_in"] == len(script) * 12
    assert c["frames"] == len(script)

    with PcapReader(cap) as reader:
        assert reader.linktype == LINKTYPE_USER0
        records = list(reader)
    assert len(records) == c["reads"]
    assert b"".join(r.data for r in records) == b"".join(map(encode_burst, script))
    # Wall-clock stamps, with the monotonic intervals the framer saw.
    assert wall_before - 10**9 < records[0].t_ns < time.time_ns()
    replayed = capture_frames(cap)
    assert [(f.pressures, f.offset, f.missed, f.resync) for f in replayed] == [
        (f.pressures, f.offset, f.missed, f.resync) for f in frames
    ]
    t0, r0 = frames[0].time, replayed[0].time
    assert t0 is not None
    assert r0 is not None
    for live, again in zip(frames, replayed, strict=True):
        assert live.time is not None
        assert again.time is not None
        assert again.time - r0 == pytest.approx(live.time - t0, abs=1e-6)


def test_byte_loss_never_invents_frames() -> None:
    script = grab_release(260, seed=11)

    async def main() -> tuple[list[GloveFrame], GloveEmulator]:
        faults = LinkFaults(byte_loss=1e-3)
        async with GloveEmulator(script, faults=faults, seed=2) as emu:
            frames, _ = await stream(emu, SerialLinkConfig(emu.path))
            return frames, emu

    frames, emu = run(main())
    assert emu.counters["bytes_lost"] > 0  # the seed was picked so that loss happens
    score = score_frames(timed(frames), emu.messages)
    assert score.false_frames == 0
    assert score.duplicates == 0
    # Recall is the framer's concern (and a loaded CPU merges reads); a sanity bound only.
    assert score.recall >= 0.9


def test_reconnects_within_the_backoff_cap_of_replug(
    tmp_path: Path, recorder: type[RecordingReconnect]
) -> None:
    link_path = tmp_path / "hrc-glove"
    script = random_walk(400, seed=3, p255=0.05)
    # A short cap, so that a few failed opens reach it (the default is 1 s).
    config = SerialLinkConfig(str(link_path), backoff_max_s=0.2)

    async def main() -> None:
        frames: list[GloveFrame] = []
        async with GloveEmulator(script, loop=True, link_path=link_path) as emu:
            link = SerialGloveLink(config, frames.append)
            task = asyncio.create_task(link.run())
            try:
                await async_wait_until(lambda: len(frames) >= 20, what="20 frames")
                emu.unplug()
                await async_wait_until(
                    lambda: link.counters["disconnects"] == 1, what="the disconnect"
                )
                t_lost, n_lost = time.monotonic(), len(frames)  # the framer was flushed
                # Unplugged for a while: the backoff grows to its cap (each attempt fails).
                await async_wait_until(
                    lambda: link.counters["open_failures"] >= 5, what="5 failed opens"
                )
                n = len(frames)
                failures = link.counters["open_failures"]
                emu.replug()
                t_replug = time.monotonic()
                await async_wait_until(lambda: len(frames) > n, what="a frame after replug")
                first = frames[n]
                await async_wait_until(lambda: len(frames) >= n + 20, what="20 more frames")
            finally:
                link.stop()
                await asyncio.wait_for(task, 30)
        # Nothing invented while unplugged: no frame between the loss and the replug.
        assert n == n_lost
        assert all(f.time is not None and f.time <= t_lost for f in frames[:n])
        assert all(f.time is not None and f.time >= t_replug for f in frames[n:])
        assert first.resync
        # Within backoff_max_s of replug: the first attempt after it connected, and no
        # wait between attempts was longer than the cap.
        c = link.counters
        assert c["open_failures"] == failures
        (retry,) = recorder.made
        assert retry.delays[:5] == [0.05, 0.1, 0.2, 0.2, 0.2]  # it backs off, up to the cap
        assert max(retry.delays) == config.backoff_max_s
        # Every frame is a message that was sent.
        score = score_frames(timed(frames), emu.messages)
        assert score.false_frames == 0
        assert score.duplicates == 0
        assert (c["opens"], c["disconnects"]) == (2, 1)
        assert link.last_error is not None

    run(main())


def test_open_failures_back_off_and_stop_is_prompt(
    tmp_path: Path, recorder: type[RecordingReconnect]
) -> None:
    absent = str(tmp_path / "absent")

    async def main() -> SerialGloveLink:
        link = SerialGloveLink(
            SerialLinkConfig(absent, backoff_initial_s=0.01, backoff_max_s=0.04), lambda f: None
        )
        task = asyncio.create_task(link.run())
        await async_wait_until(lambda: link.counters["open_failures"] >= 5, what="5 failures")
        link.stop()
        await asyncio.wait_for(task, 30)
        return link

    link = run(main())
    (retry,) = recorder.made
    # A wait before every attempt, doubling up to the cap: a handful, not a busy loop.
    n = link.counters["open_failures"]
    assert retry.delays[: n - 1] == [0.01, 0.02, 0.04, 0.04, 0.04, 0.04][: n - 1]
    assert link.counters["opens"] == 0
    assert not link.connected

    # Stop is prompt: a link in an hour-long backoff returns when stopped.
    async def stop_in_backoff() -> None:
        link = SerialGloveLink(
            SerialLinkConfig(absent, backoff_initial_s=3600.0, backoff_max_s=3600.0),
            lambda f: None,
        )
        task = asyncio.create_task(link.run())
        made = RecordingReconnect.made
        await async_wait_until(
            lambda: made and made[0].waiting.is_set(), what="the link waiting in its backoff"
        )
        link.stop()
        await asyncio.wait_for(task, 30)  # far less than the hour it was waiting
        assert link.counters["open_failures"] == 1

    RecordingReconnect.made = []
    run(stop_in_backoff())
    assert recorder.made[0].delays == [3600.0]
    assert recorder.made[0].stopped_waits == 1  # ended by the stop, not by the delay


def test_gives_up_after_the_configured_time(
    tmp_path: Path, recorder: type[RecordingReconnect]
) -> None:
    async def main() -> None:
        port = str(tmp_path / "absent")
        link = SerialGloveLink(SerialLinkConfig(port, give_up_after_s=0.2), lambda f: None)
        t = time.monotonic()
        with pytest.raises(TransportError, match=r"no connection for 0\.2 s: .*absent"):
            await link.run()
        assert time.monotonic() - t >= 0.2  # not before the time
        assert link.counters["open_failures"] >= 2
        # ... and at the first failed attempt after it: every earlier one was before.
        (retry,) = recorder.made
        assert len(retry.kept_trying) == link.counters["open_failures"] - 1
        assert all(since_ok < 0.2 for since_ok in retry.kept_trying)

    run(main())


def test_an_on_frame_error_ends_run() -> None:
    def on_frame(frame: GloveFrame) -> None:
        raise RuntimeError("consumer broke")

    async def main() -> SerialGloveLink:
        async with GloveEmulator(random_walk(100, seed=1)) as emu:
            link = SerialGloveLink(SerialLinkConfig(emu.path), on_frame)
            with pytest.raises(RuntimeError, match="consumer broke"):
                await link.run()
            assert not link.connected
            return link

    assert run(main()).counters["frames"] >= 1


def test_run_twice_is_refused(tmp_path: Path) -> None:
    async def main() -> None:
        link = SerialGloveLink(SerialLinkConfig(str(tmp_path / "absent")), lambda f: None)
        task = asyncio.create_task(link.run())
        await async_wait_until(lambda: link.counters["open_failures"] >= 1, what="run() started")
        with pytest.raises(RuntimeError, match="already running"):
            await link.run()
        link.stop()
        await asyncio.wait_for(task, 30)

    run(main())


@pytest.mark.parametrize(
    "kwargs",
    [
        {"port": ""},
        {"port": "/dev/x", "baudrate": 0},
        {"port": "/dev/x", "backoff_initial_s": 0.0},
        {"port": "/dev/x", "backoff_initial_s": 2.0, "backoff_max_s": 1.0},
        {"port": "/dev/x", "give_up_after_s": 0.0},
    ],
)
def test_config_validation(kwargs: dict[str, Any]) -> None:
    with pytest.raises(ValueError):
        SerialLinkConfig(**kwargs)
