"""SerialGloveLink against the glove emulator through a real pty.

The link and the emulator share one event loop here, as pyserial-asyncio-fast
reads the pty slave like any serial port. Latency bounds are loose (a loaded
machine delays both sides).
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Coroutine
from pathlib import Path
from typing import Any

import pytest

from hrc.capture import LINKTYPE_USER0, PcapReader
from hrc.errors import TransportError
from hrc.glove.config import SerialLinkConfig
from hrc.glove.emulator import GloveEmulator
from hrc.glove.link_model import LinkFaults
from hrc.glove.message import GloveFrame, encode_burst
from hrc.glove.scoring import score_frames
from hrc.glove.script import capture_frames, grab_release, random_walk, sweep_all_values
from hrc.glove.serial_link import SerialGloveLink


def run(coro: Coroutine[Any, Any, Any], timeout: float = 15.0) -> Any:
    return asyncio.run(asyncio.wait_for(coro, timeout))


def timed(frames: list[GloveFrame]) -> list[tuple[tuple[int, ...], float]]:
    out: list[tuple[tuple[int, ...], float]] = []
    for f in frames:
        assert f.time is not None
        out.append((f.pressures, f.time))
    return out


async def wait_until(cond: Any, timeout: float = 5.0) -> None:
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            raise TimeoutError("condition not met")
        await asyncio.sleep(0.005)


async def stream(
    emu: GloveEmulator, config: SerialLinkConfig
) -> tuple[list[GloveFrame], SerialGloveLink]:
    """Run a link until the emulator's script has been sent and read."""
    frames: list[GloveFrame] = []
    link = SerialGloveLink(config, frames.append)
    task = asyncio.create_task(link.run())
    try:
        await emu.wait_finished()
        await wait_until(lambda: link.counters["bytes"] >= emu.counters["bytes_written"])
        await asyncio.sleep(0.05)
    finally:
        link.stop()
        await asyncio.wait_for(task, 2.0)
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


def test_reconnects_within_a_second_of_replug(tmp_path: Path) -> None:
    link_path = tmp_path / "hrc-glove"
    script = random_walk(400, seed=3, p255=0.05)

    async def main() -> None:
        frames: list[GloveFrame] = []
        async with GloveEmulator(script, loop=True, link_path=link_path) as emu:
            link = SerialGloveLink(SerialLinkConfig(str(link_path)), frames.append)
            task = asyncio.create_task(link.run())
            try:
                await wait_until(lambda: len(frames) >= 20)
                emu.unplug()
                t_unplug = time.monotonic()
                await wait_until(lambda: link.counters["disconnects"] == 1)
                await asyncio.sleep(0.9)  # long enough for the backoff to grow
                n = len(frames)
                emu.replug()
                t_replug = time.monotonic()
                await wait_until(lambda: len(frames) > n, timeout=3.0)
                first = frames[n]
                await wait_until(lambda: len(frames) >= n + 20)
            finally:
                link.stop()
                await asyncio.wait_for(task, 2.0)
        assert first.time is not None
        assert first.time - t_replug < 1.5
        assert first.resync
        # Nothing invented while unplugged; every frame is a message that was sent.
        assert all(f.time is not None for f in frames)
        assert not [f for f in frames if t_unplug < f.time < t_replug]  # type: ignore[operator]
        score = score_frames(timed(frames), emu.messages)
        assert score.false_frames == 0
        assert score.duplicates == 0
        c = link.counters
        assert (c["opens"], c["disconnects"]) == (2, 1)
        assert c["open_failures"] >= 1  # the symlink was gone meanwhile
        assert link.last_error is not None

    run(main())


def test_open_failures_back_off_and_stop_is_prompt(tmp_path: Path) -> None:
    async def main() -> SerialGloveLink:
        link = SerialGloveLink(SerialLinkConfig(str(tmp_path / "absent")), lambda f: None)
        task = asyncio.create_task(link.run())
        await asyncio.sleep(0.5)
        t = time.monotonic()
        link.stop()
        await asyncio.wait_for(task, 2.0)
        assert time.monotonic() - t < 0.5
        return link

    link = run(main())
    # Attempts at ~0, 0.05, 0.15, 0.35 s: a handful, not a busy loop.
    assert 2 <= link.counters["open_failures"] <= 8
    assert link.counters["opens"] == 0
    assert not link.connected


def test_gives_up_after_the_configured_time(tmp_path: Path) -> None:
    async def main() -> None:
        port = str(tmp_path / "absent")
        link = SerialGloveLink(SerialLinkConfig(port, give_up_after_s=0.2), lambda f: None)
        t = time.monotonic()
        with pytest.raises(TransportError, match=r"no connection for 0\.2 s: .*absent"):
            await link.run()
        assert 0.2 <= time.monotonic() - t < 1.5
        assert link.counters["open_failures"] >= 2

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
        await asyncio.sleep(0)
        with pytest.raises(RuntimeError, match="already running"):
            await link.run()
        link.stop()
        await asyncio.wait_for(task, 2.0)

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
