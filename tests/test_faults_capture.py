"""Disk full under the session capture: the human daemon keeps streaming and says so."""

from __future__ import annotations

import asyncio
import os
from typing import Any

import pytest

from hrc.faults.system import LoopbackSystem, SystemConfig, wait_for
from hrc.human.session_capture import SessionCapture


async def _full_disk() -> dict[str, Any]:
    async with LoopbackSystem(SystemConfig(capture_path="/dev/full")) as s:
        hd, rd = s.human, s.robot
        assert hd is not None and rd is not None and hd.capture is not None
        await wait_for(lambda: bool(hd.capture is not None and hd.capture.failed), 10, "ENOSPC")
        n = rd.receiver.counters["frames"]
        await wait_for(lambda: rd.receiver.counters["frames"] > n + 80, 10, "frames after it")
        return {"failed": hd.capture.failed, "status": hd.status_counters()}


@pytest.mark.slow
@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full (Linux)")
def test_disk_full_stops_the_capture_not_the_daemon() -> None:
    r = asyncio.run(asyncio.wait_for(_full_disk(), 90))
    assert "space" in r["failed"].lower()
    assert r["status"]["capture_failed"] == r["failed"]


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full (Linux)")
def test_capture_write_errors_never_raise_and_stop_the_capture() -> None:
    cap = SessionCapture("/dev/full")
    for k in range(5000):  # ~60 kB: past any write buffer
        cap.glove_read(k, b"\xff" * 12)
    cap.flush()
    assert cap.failed
    n = cap.records
    cap.mocap(1, b"x" * 100)
    cap.datagram(2, ("127.0.0.1", 1), ("127.0.0.1", 2), b"y")
    assert cap.records == n  # nothing more is attempted
    cap.close()  # no exception either
