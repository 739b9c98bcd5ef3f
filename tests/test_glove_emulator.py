"""The glove emulator on a real pty, read through the slave device as a host would.

No assertion depends on how fast the machine is: the host reads until it has
the bytes it expects (with a bounded wait), and timing is checked as what the
emulator guarantees by construction: no message is written, nor seen by the
host, before its deadline. (A loaded machine makes messages late, never early.)
"""

from __future__ import annotations

import asyncio
import os
import select
import signal
import subprocess
import sys
import time
import tty
from collections.abc import Coroutine
from pathlib import Path
from typing import Any

import pytest
from conftest import WAIT_S, wait_until

from hrc.capture import LINKTYPE_USER0, PcapWriter
from hrc.glove.config import GloveEmulatorConfig
from hrc.glove.emulator import GloveEmulator
from hrc.glove.link_model import LinkFaults
from hrc.glove.message import BURST_SIZE, encode_burst
from hrc.glove.script import random_walk, static, sweep_all_values

EPOCH_NS = 1_700_000_000_000_000_000
REPO = Path(__file__).resolve().parents[1]


def bursts(script: list[tuple[int, int, int, int, int]]) -> bytes:
    return b"".join(map(encode_burst, script))


def run(coro: Coroutine[Any, Any, Any], timeout: float = 2 * WAIT_S) -> Any:
    return asyncio.run(asyncio.wait_for(coro, timeout))


class Port:
    """The host side: the pty slave opened raw and read with select."""

    def __init__(self, path: str) -> None:
        self.fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        tty.setraw(self.fd)
        self.closed_by_device = False

    def write(self, data: bytes) -> None:
        os.write(self.fd, data)

    def _read_once(self, timeout_s: float) -> bytes | None:
        """One read: None when nothing came within ``timeout_s``, b"" when the device went."""
        ready, _, _ = select.select([self.fd], [], [], max(0.0, timeout_s))
        if not ready:
            return None
        try:
            data = os.read(self.fd, 4096)
        except BlockingIOError:
            return None
        except OSError:
            data = b""
        if not data:  # EOF/EIO: the device went away
            self.closed_by_device = True
        return data

    def reads_until(self, n_bytes: int, timeout_s: float = WAIT_S) -> list[tuple[float, bytes]]:
        """(arrival time, data) of every read until ``n_bytes`` came; fails after the bound."""
        out: list[tuple[float, bytes]] = []
        total = 0
        end = time.monotonic() + timeout_s
        while total < n_bytes:
            data = self._read_once(end - time.monotonic())
            if data == b"":
                raise AssertionError(f"the device went away after {total} of {n_bytes} bytes")
            if data is None:
                if time.monotonic() > end:
                    raise AssertionError(f"timed out after {timeout_s} s: {total}/{n_bytes} bytes")
                continue
            out.append((time.monotonic(), data))
            total += len(data)
        return out

    def read_until(self, n_bytes: int, timeout_s: float = WAIT_S) -> bytes:
        return b"".join(d for _, d in self.reads_until(n_bytes, timeout_s))

    def read_until_closed(self, timeout_s: float = WAIT_S) -> bytes:
        """Everything until the device closes its end (as a pulled cable does)."""
        got = bytearray()
        end = time.monotonic() + timeout_s
        while True:
            data = self._read_once(end - time.monotonic())
            if data == b"":
                return bytes(got)
            if data is None:
                if time.monotonic() > end:
                    raise AssertionError(f"timed out after {timeout_s} s: the device stayed open")
                continue
            got += data

    def available(self) -> bytes:
        """What the device has written so far and the host not yet read (no waiting)."""
        got = bytearray()
        while (data := self._read_once(0.0)) is not None and data:
            got += data
        return bytes(got)

    def close(self) -> None:
        os.close(self.fd)


def test_sends_nothing_until_it_reads_1_then_doubled_messages() -> None:
    script = sweep_all_values()[:30]
    with GloveEmulator(script) as emu:
        port = Port(emu.path)
        try:
            port.write(b"0x\r\n2")  # not the start byte: still silent
            # Once the emulator has read those bytes, it has decided not to start.
            wait_until(lambda: emu.counters["host_bytes"] == 5, what="the emulator reading")
            assert not emu.started
            assert emu.counters["messages_sent"] == 0
            assert port.available() == b""
            port.write(b"1")
            data = port.read_until(30 * BURST_SIZE)
        finally:
            port.close()
        assert emu.wait_finished_blocking(WAIT_S)
    assert data == bursts(script)
    assert data[:12] == bytes([0xFF, 0, 51, 102, 153, 204]) * 2
    c = emu.counters
    assert (c["starts"], c["host_bytes"], c["messages_sent"]) == (1, 6, 30)
    assert [m.pressures for m in emu.messages] == script
    assert [m.k for m in emu.messages] == list(range(30))
    assert all(m.intact for m in emu.messages)


def test_no_message_comes_before_its_deadline() -> None:
    script = static((1, 2, 3, 4, 5), 41)
    with GloveEmulator(script) as emu:
        period, jitter = emu.period_s, emu.jitter_s
        port = Port(emu.path)
        try:
            t_start = time.monotonic()  # the glove starts after it reads this '1'
            port.write(b"1")
            reads = port.reads_until(41 * BURST_SIZE)
        finally:
            port.close()
    sent = [m.t_sent for m in emu.messages]
    assert len(sent) == 41
    # Message k is due k periods after the start (+- jitter), on absolute deadlines:
    # on a slow machine a message is late, never early.
    assert all(t >= t_start + k * period - 2 * jitter for k, t in enumerate(sent))
    # The host sees the same pace: by any read, no more messages than were due.
    total = 0
    for t_read, data in reads:
        total += len(data)
        due = int((t_read - t_start + 2 * jitter) / period) + 1
        assert total <= due * BURST_SIZE, (t_read - t_start, total)


def test_without_wait_for_start_it_streams_at_once() -> None:
    script = random_walk(400, seed=8)  # ~4.6 s: still streaming while the host reads
    with GloveEmulator(script, wait_for_start=False) as emu:
        # Streaming before anyone opened the port.
        wait_until(lambda: emu.counters["messages_sent"] >= 3, what="messages before the open")
        port = Port(emu.path)  # (opening raw flushes what was queued)
        try:
            data = port.read_until(5 * BURST_SIZE)
            data += port.available()
        finally:
            port.close()
    # Whole bursts, in order, from some message on: writes are atomic.
    assert len(data) % BURST_SIZE == 0
    at = bursts(script).find(data)
    assert at >= 0 and at % BURST_SIZE == 0
    assert emu.counters["starts"] == 0


def received_with(faults: LinkFaults, script: list[Any], seed: int = 3) -> tuple[bytes, Any]:
    with GloveEmulator(script, faults=faults, seed=seed, jitter_s=0.0) as emu:
        port = Port(emu.path)
        try:
            port.write(b"1")
            assert emu.wait_finished_blocking(WAIT_S)
            # Finished: every byte it wrote is queued for the host, and no more will come.
            data = port.read_until(emu.counters["bytes_written"])
            data += port.available()
        finally:
            port.close()
    return data, emu


def test_byte_faults_change_bytes_and_are_recorded() -> None:
    script = random_walk(60, seed=1)
    clean = bursts(script)
    data, emu = received_with(LinkFaults(byte_loss=0.02, bit_flip=0.02), script)
    c = emu.counters
    assert data != clean
    assert c["bytes_lost"] > 0
    assert c["bits_flipped"] > 0
    assert len(data) == len(clean) - c["bytes_lost"] == c["bytes_written"]
    damaged = [m for m in emu.messages if not m.intact]
    assert 0 < len(damaged) < len(script)
    # Every intact message arrived as its exact burst, in order.
    pos = 0
    for m in emu.messages:
        if m.intact:
            pos = data.index(encode_burst(m.pressures), pos) + BURST_SIZE
    # Same seed, same faults: the ground truth is reproducible.
    again, emu2 = received_with(LinkFaults(byte_loss=0.02, bit_flip=0.02), script)
    assert again == data
    assert emu2.messages[-1].intact == emu.messages[-1].intact


def test_stalls_deliver_everything_late() -> None:
    script = random_walk(80, seed=2)
    faults = LinkFaults(stall_rate_hz=10.0, stall_s=(0.05, 0.05))
    with GloveEmulator(script, faults=faults, seed=4) as emu:
        port = Port(emu.path)
        try:
            port.write(b"1")
            reads = port.reads_until(80 * BURST_SIZE)
        finally:
            port.close()
    assert b"".join(d for _, d in reads) == bursts(script)
    assert emu.counters["stalls"] >= 1
    assert all(end - start == pytest.approx(0.05) for start, end in emu.stalls)
    # A 50 ms stall holds back ~4 messages that then arrive in one write.
    assert max(len(d) for _, d in reads) >= 3 * BURST_SIZE
    assert all(m.intact for m in emu.messages)


def test_garbage_between_bursts() -> None:
    script = random_walk(60, seed=5)
    data, emu = received_with(LinkFaults(garbage_rate_hz=30.0, garbage_len=(1, 4)), script)
    assert emu.counters["garbage_bytes"] > 0
    assert len(data) == len(bursts(script)) + emu.counters["garbage_bytes"]
    pos = 0
    for p in script:
        pos = data.index(encode_burst(p), pos) + BURST_SIZE


def test_symlink_follows_unplug_and_replug(tmp_path: Path) -> None:
    link = tmp_path / "hrc-glove"
    script = static((5, 5, 5, 5, 5), 20) + static((6, 6, 6, 6, 6), 500)
    with GloveEmulator(script, link_path=link) as emu:
        assert os.readlink(link) == emu.path
        port = Port(str(link))
        port.write(b"1")
        assert port.read_until(20 * BURST_SIZE)[:12] == encode_burst((5,) * 5)
        emu.unplug()
        assert not emu.plugged
        assert not link.exists()
        assert not link.is_symlink()
        port.read_until_closed()  # the host's read fails, as on a pulled USB cable
        assert port.closed_by_device
        port.close()
        with pytest.raises(RuntimeError, match="not plugged"):
            _ = emu.path
        emu.replug()
        assert os.readlink(link) == emu.path
        port = Port(str(link))
        try:
            # A power-cycled glove waits for '1' again: once it has read another byte,
            # it still has not started, and has sent nothing since the replug.
            sent = emu.counters["messages_sent"]
            host_bytes = emu.counters["host_bytes"]
            port.write(b"0")
            wait_until(lambda: emu.counters["host_bytes"] > host_bytes, what="the glove reading")
            assert not emu.started
            assert emu.counters["messages_sent"] == sent
            assert port.available() == b""
            port.write(b"1")
            data = port.read_until(3 * BURST_SIZE)
        finally:
            port.close()
        assert data[:BURST_SIZE] in (encode_burst((5,) * 5), encode_burst((6,) * 5))
        c = emu.counters
        assert (c["plugs"], c["unplugs"], c["starts"]) == (2, 1, 2)
    assert not link.is_symlink()


def test_link_path_never_clobbers_a_real_file(tmp_path: Path) -> None:
    path = tmp_path / "not-a-link"
    path.write_text("keep me")
    with pytest.raises(FileExistsError), GloveEmulator(static((1,) * 5, 1), link_path=path):
        pass
    assert path.read_text() == "keep me"


def write_capture(path: Path, chunks: list[tuple[float, bytes]]) -> None:
    with PcapWriter(path, LINKTYPE_USER0, nanosecond=False) as w:
        for t, data in chunks:
            w.write((EPOCH_NS + round(t * 1e9), data))


def test_replays_a_capture_at_recorded_timing(tmp_path: Path) -> None:
    burst = encode_burst((1, 2, 3, 4, 255))
    chunks = [(0.0, burst[:5]), (0.001, burst[5:]), (0.05, burst), (0.1, burst + burst[:3])]
    path = tmp_path / "glove.pcap"
    write_capture(path, chunks)
    with GloveEmulator(capture=path) as emu:
        port = Port(emu.path)
        try:
            t_start = time.monotonic()  # the replay starts after it reads this '1'
            port.write(b"1")
            reads = port.reads_until(sum(len(d) for _, d in chunks))
        finally:
            port.close()
        assert emu.wait_finished_blocking(WAIT_S)
    assert b"".join(d for _, d in reads) == b"".join(d for _, d in chunks)
    # At recorded timing: by any read, only the chunks already due (never early).
    total = 0
    for t_read, data in reads:
        total += len(data)
        assert total <= sum(len(d) for t, d in chunks if t <= t_read - t_start)
    assert reads[-1][0] - t_start >= 0.1
    assert not emu.messages  # a capture has no message-level ground truth


def test_loop_restarts_the_script() -> None:
    script = [(1,) * 5, (2,) * 5, (3,) * 5]
    with GloveEmulator(script, loop=True) as emu:
        port = Port(emu.path)
        try:
            port.write(b"1")
            data = port.read_until(8 * BURST_SIZE)
        finally:
            port.close()
        assert not emu.wait_finished_blocking(0.0)
    assert data[: 8 * BURST_SIZE] == bursts((script * 3)[:8])


def test_async_context_manager() -> None:
    async def main() -> bytes:
        script = random_walk(10, seed=9)
        async with GloveEmulator(script) as emu:
            loop = asyncio.get_running_loop()
            fd = os.open(emu.path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
            tty.setraw(fd)
            got = bytearray()
            done = asyncio.Event()

            def readable() -> None:
                got.extend(os.read(fd, 4096))
                if len(got) >= 10 * BURST_SIZE:
                    done.set()

            loop.add_reader(fd, readable)
            try:
                os.write(fd, b"1")
                await emu.wait_finished()
                await done.wait()
            finally:
                loop.remove_reader(fd)
                os.close(fd)
            assert got == bursts(script)
            return bytes(got)

    assert run(main())


def test_bad_scripts_and_configs_fail_early() -> None:
    with pytest.raises(ValueError, match="5 pressures"):
        GloveEmulator([(1, 2, 3, 4, 256)])
    with pytest.raises(ValueError, match="not both"):
        GloveEmulator([(1,) * 5], capture="x.pcap")
    with pytest.raises(ValueError, match="jitter"):
        GloveEmulator([(1,) * 5], period_s=0.01, jitter_s=0.006)
    for bad in (
        {"period_s": 0.0},
        {"jitter_s": 0.01},
        {"byte_loss": 2.0},
        {"stall_s": (0.05, 0.01)},
        {"garbage_rate_hz": -1.0},
        {"script": "a.txt", "capture": "b.pcap"},
    ):
        with pytest.raises(ValueError):
            GloveEmulatorConfig(**bad)


def test_from_config_plays_a_text_script(tmp_path: Path) -> None:
    path = tmp_path / "grasp.txt"
    path.write_text("0 1 2 3 4 5\n11.5 255 255 255 255 255\n23 0 0 0 0 0\n")
    emu = GloveEmulator.from_config(GloveEmulatorConfig(script=str(path), loop=False))
    with emu:
        port = Port(emu.path)
        try:
            port.write(b"1")
            data = port.read_until(3 * BURST_SIZE)
        finally:
            port.close()
    assert data == bursts([(1, 2, 3, 4, 5), (255,) * 5, (0,) * 5])


def test_serve_prints_paths_and_stops_on_sigterm(tmp_path: Path) -> None:
    link = tmp_path / "glove"
    code = (
        "import asyncio\n"
        "from hrc.glove.emulator import GloveEmulatorConfig, serve\n"
        f"asyncio.run(serve(GloveEmulatorConfig(link_path={str(link)!r}, seed=1)))\n"
    )
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen(
        [sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, env=env
    )
    try:
        assert proc.stdout is not None
        pty_line = proc.stdout.readline().strip()
        link_line = proc.stdout.readline().strip()
        assert pty_line.startswith("pty: /dev/")
        assert link_line == f"link: {link}"
        assert os.readlink(link) == pty_line.removeprefix("pty: ")
        port = Port(str(link))
        try:
            port.write(b"1")
            data = port.read_until(BURST_SIZE)
        finally:
            port.close()
        assert data[0] == 0xFF
        assert data[:6] == data[6:12]
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=WAIT_S) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert not link.is_symlink()


def test_the_ground_truth_can_be_bounded() -> None:
    emu = GloveEmulator(static([1, 2, 3, 4, 5], 5), keep_messages=2)
    assert emu.messages.maxlen == 2
