"""The BLE glove link: notification validation, and what can be run without a radio.

No BLE adapter is available to these tests, so the connection path (scan,
connect, subscribe, reconnect on a real disconnect) is not exercised against a
device. What is tested: ``BleMessageDecoder`` (the whole notification-handling
logic, property-based), ``BleGloveLink.on_notify`` (the callback bleak calls),
that ``run()`` counts failed connection attempts and stops promptly when no
adapter or device is found, and that importing the module does not import
bleak.
"""

from __future__ import annotations

import asyncio
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from conftest import WAIT_S, async_wait_until
from hypothesis import given
from hypothesis import strategies as st

from hrc.errors import TransportError
from hrc.glove.ble_link import BleGloveLink, BleMessageDecoder
from hrc.glove.config import BleLinkConfig
from hrc.glove.message import GloveFrame, encode_burst

REPO = Path(__file__).resolve().parents[1]
SERVICE = "6e400001-b5a3-f393-e0a9-e50e24dcca9e"
CHAR = "6e400003-b5a3-f393-e0a9-e50e24dcca9e"

pressures_st = st.tuples(*[st.integers(0, 255)] * 5)


def config(**kwargs: Any) -> BleLinkConfig:
    base: dict[str, Any] = {
        "service_uuid": SERVICE,
        "characteristic_uuid": CHAR,
        "address": "00:11:22:33:44:55",
    }
    return BleLinkConfig(**{**base, **kwargs})


def total_rejected(d: BleMessageDecoder) -> int:
    c = d.counters
    return c.bad_length + c.bad_header + c.mismatched


@given(pressures_st, st.floats(0, 1e6))
def test_doubled_message_decodes(p: tuple[int, int, int, int, int], t: float) -> None:
    d = BleMessageDecoder(duplicated=True)
    frame = d.decode(encode_burst(p), t)
    assert frame == GloveFrame(p, t, missed=0, resync=True, offset=0)
    assert d.counters.frames == 1


@given(pressures_st, st.integers(0, 11), st.integers(1, 255))
def test_doubled_copies_that_disagree_are_rejected(
    p: tuple[int, int, int, int, int], i: int, xor: int
) -> None:
    data = bytearray(encode_burst(p))
    data[i] ^= xor
    d = BleMessageDecoder(duplicated=True)
    assert d.decode(data, 1.0) is None
    assert total_rejected(d) == 1
    assert (d.counters.bad_header if i in (0, 6) else d.counters.mismatched) == 1


@given(pressures_st, st.floats(0, 1e6))
def test_single_message_decodes_and_doubled_is_refused(
    p: tuple[int, int, int, int, int], t: float
) -> None:
    d = BleMessageDecoder(duplicated=False)
    assert d.decode(encode_burst(p)[:6], t) == GloveFrame(p, t, resync=True)
    assert d.decode(encode_burst(p), t) is None
    assert d.counters.bad_length == 1


@given(st.booleans(), st.lists(st.binary(max_size=16), max_size=30))
def test_arbitrary_notifications_never_make_unsupported_frames(
    duplicated: bool, notifications: list[bytes]
) -> None:
    d = BleMessageDecoder(duplicated=duplicated)
    size = 12 if duplicated else 6
    dropped = missed = offset = 0
    first = True
    for k, data in enumerate(notifications):
        frame = d.decode(data, float(k))
        valid = (
            len(data) == size
            and data[0] == 0xFF
            and (not duplicated or (data[6] == 0xFF and data[:6] == data[6:]))
        )
        if valid:
            assert frame == GloveFrame(
                tuple(data[1:6]),  # type: ignore[arg-type]
                float(k),
                missed=dropped,
                resync=first,
                offset=offset,
            )
            missed += dropped
            dropped, first = 0, False
        else:
            assert frame is None
            dropped += 1
        offset += len(data)
    c = d.counters
    assert c.notifications == len(notifications) == c.frames + total_rejected(d)
    assert c.missed == missed


def test_missed_counts_dropped_notifications_and_reset_marks_resync() -> None:
    d = BleMessageDecoder()
    good = encode_burst((1, 2, 3, 4, 5))
    assert d.decode(good, 0.0) is not None
    assert d.decode(good[:7], 0.01) is None
    assert d.decode(b"\x00" * 12, 0.02) is None
    frame = d.decode(good, 0.03)
    assert frame is not None
    assert (frame.missed, frame.resync, frame.offset) == (2, False, 31)
    assert d.counters.missed == 2
    d.reset()
    frame = d.decode(good, 0.04)
    assert frame is not None
    assert (frame.missed, frame.resync, frame.offset) == (0, True, 0)
    assert d.counters.as_dict() == {
        "notifications": 5,
        "frames": 3,
        "bad_length": 1,
        "bad_header": 1,
        "mismatched": 0,
        "missed": 2,
    }


def test_on_notify_stamps_and_delivers() -> None:
    frames: list[GloveFrame] = []
    link = BleGloveLink(config(), frames.append)
    before = time.monotonic()
    link.on_notify(None, bytearray(encode_burst((9, 8, 7, 6, 255))))
    link.on_notify(None, bytearray(b"\xff\x01\x02"))
    assert len(frames) == 1
    assert frames[0].pressures == (9, 8, 7, 6, 255)
    assert frames[0].time is not None
    assert before <= frames[0].time <= time.monotonic()
    assert link.counters["bad_length"] == 1


def test_run_counts_failed_connections_and_stops_promptly() -> None:
    async def main() -> BleGloveLink:
        # An hour's backoff after the first failure: stopping must not wait it out.
        link = BleGloveLink(
            config(scan_timeout_s=0.2, backoff_initial_s=3600.0, backoff_max_s=3600.0),
            lambda f: None,
        )
        task = asyncio.create_task(link.run())
        # Counted just before the backoff starts (no adapter, or no such device).
        await async_wait_until(lambda: link.counters["connect_failures"] >= 1, what="a failure")
        link.stop()
        await asyncio.wait_for(task, WAIT_S)  # far less than the hour it was waiting
        return link

    link = asyncio.run(asyncio.wait_for(main(), 2 * WAIT_S))
    assert link.counters["connect_failures"] == 1  # it was in the backoff when stopped
    assert link.counters["connects"] == 0
    assert link.last_error is not None
    assert not link.connected


def test_run_gives_up_after_the_configured_time() -> None:
    async def main() -> None:
        link = BleGloveLink(
            config(scan_timeout_s=0.1, backoff_initial_s=0.05, give_up_after_s=0.3),
            lambda f: None,
        )
        with pytest.raises(TransportError, match=r"no connection for 0\.3 s"):
            await link.run()

    asyncio.run(asyncio.wait_for(main(), 2 * WAIT_S))


def test_importing_never_needs_bleak() -> None:
    code = (
        "import sys\n"
        "import hrc.glove.ble_link, hrc.glove.source\n"
        "assert 'bleak' not in sys.modules, 'bleak imported'\n"
    )
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    subprocess.run([sys.executable, "-c", code], check=True, env=env, timeout=30)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"address": None},
        {"name": "glove"},
        {"scan_timeout_s": 0.0},
        {"service_uuid": ""},
        {"backoff_initial_s": 3.0},
        {"give_up_after_s": -1.0},
    ],
)
def test_config_validation(kwargs: dict[str, Any]) -> None:
    with pytest.raises(ValueError):
        config(**kwargs)
