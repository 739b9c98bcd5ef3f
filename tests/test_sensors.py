"""Generic BLE sensors (hrc.human.sensors) and their capture records
(hrc.human.sensor_record): config, the sans-IO decoder (whole, packed, byte by
byte, garbage), the record codec (round trip, garbage), the connection loop with
bleak's client replaced at the seam (notify, polled reads, reconnect), the
``[[sensors]]`` config tables, and the session capture's link type 149."""

from __future__ import annotations

import asyncio
import math
import struct
import time
from pathlib import Path
from typing import Any, ClassVar

import msgpack
import pytest
from conftest import async_wait_until
from hypothesis import given
from hypothesis import strategies as st

from hrc.capture import open_capture
from hrc.capture.linktype import LINKTYPE_USER2
from hrc.errors import ConfigError, DecodeError
from hrc.human.config import load_human_config
from hrc.human.sensor_record import SensorSample, decode_sensor_record, encode_sensor_record
from hrc.human.sensors import BleSensor, BleSensorConfig, SampleDecoder, SensorSet, value_count
from hrc.human.session_capture import SessionCapture

BASE: dict[str, Any] = {
    "id": "room",
    "address": "AA:BB:CC:DD:EE:FF",
    "service": "181a",
    "characteristic": "00002a6e-0000-1000-8000-00805f9b34fb",
    "format": "<f",
    "values": ("temperature",),
}


def sensor_config(**kw: Any) -> BleSensorConfig:
    return BleSensorConfig(**{**BASE, **kw})


# -- config -------------------------------------------------------------------------


def test_value_count() -> None:
    assert value_count("<f") == 1
    assert value_count("<3hxB") == 4
    assert value_count(">d") == 1
    for bad in ("", "<s", "<4s", "?", "<fP", "hello world", "<0f"):
        with pytest.raises(ValueError, match="format"):
            value_count(bad)


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"id": "Room 1"}, "id"),
        ({"address": None}, "address or name"),
        ({"name": "env"}, "address or name"),
        ({"service": "nope"}, "service"),
        ({"characteristic": "12345"}, "characteristic"),
        ({"format": "<ff"}, "values"),
        ({"values": ("a", "a"), "format": "<ff"}, "distinct"),
        ({"units": ("C", "F")}, "units"),
        ({"rate_hz": 0.0}, "rate_hz"),
        ({"backoff_initial_s": 60.0}, "backoff"),
    ],
)
def test_sensor_config_validation(kw: dict[str, Any], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        sensor_config(**kw)


def test_sensors_tables_in_the_human_config(tmp_path: Path) -> None:
    text = (
        '[glove]\nkind = "sim"\n[mocap]\nkind = "sim"\n'
        '[dashboard]\nenabled = true\nbind = "127.0.0.1:0"\n'
        '[[sensors]]\nid = "room"\nname = "hrc-env"\nservice = "181a"\n'
        'characteristic = "2a6e"\nformat = "<hh"\nvalues = ["t", "h"]\nunits = ["cC", "%"]\n'
        "rate_hz = 2\n"
        '[[sensors]]\nid = "force"\naddress = "AA:BB:CC:DD:EE:FF"\nservice = "181a"\n'
        'characteristic = "2a6f"\nformat = "<f"\nvalues = ["newton"]\n'
    )
    p = tmp_path / "h.toml"
    p.write_text(text, encoding="utf-8")
    cfg = load_human_config(p)
    assert [s.id for s in cfg.sensors] == ["room", "force"]
    assert cfg.sensors[0].n_values == 2 and cfg.sensors[0].rate_hz == 2.0
    assert cfg.sensors[1].rate_hz is None and cfg.dashboard.enabled
    p.write_text(text.replace('id = "force"', 'id = "room"'), encoding="utf-8")
    with pytest.raises(ConfigError, match="its own id"):
        load_human_config(p)
    p.write_text(text.replace('format = "<f"', 'format = "<4s"'), encoding="utf-8")
    with pytest.raises(ConfigError, match=r"sensors\[1\].*format"):
        load_human_config(p)


# -- the decoder --------------------------------------------------------------------

floats = st.floats(allow_nan=False, allow_infinity=False, width=32)


@given(st.lists(st.tuples(floats, st.integers(-32768, 32767)), min_size=1, max_size=8))
def test_decoder_whole_and_packed_payloads(samples: list[tuple[float, int]]) -> None:
    d = SampleDecoder("<fh")
    one = struct.pack("<fh", *samples[0])
    assert d.decode(one) == [(samples[0][0], float(samples[0][1]))]
    packed = b"".join(struct.pack("<fh", *s) for s in samples)
    assert d.decode(packed) == [(a, float(b)) for a, b in samples]
    assert d.counters.samples == 1 + len(samples) and d.counters.bad_length == 0


@given(floats)
def test_decoder_byte_by_byte_gives_nothing_and_counts(v: float) -> None:
    d = SampleDecoder("<f")
    data = struct.pack("<f", v)
    assert [d.decode(data[i : i + 1]) for i in range(4)] == [[], [], [], []]
    assert d.counters.bad_length == 4 and d.counters.samples == 0
    assert d.decode(data) == [(v,)]


@given(st.binary(max_size=64))
def test_decoder_garbage_never_raises_and_is_counted(data: bytes) -> None:
    d = SampleDecoder("<hf")
    out = d.decode(data)
    c = d.counters
    if not data or len(data) % 6:
        assert out == [] and c.bad_length == 1
    else:
        assert len(out) + c.non_finite == len(data) // 6
        assert all(math.isfinite(v) for s in out for v in s)


def test_decoder_drops_non_finite_samples() -> None:
    d = SampleDecoder("<f")
    assert d.decode(struct.pack("<fff", 1.0, math.nan, math.inf)) == [(1.0,)]
    assert d.counters.non_finite == 2


# -- capture records (link type 149) -------------------------------------------------

sample_st = st.builds(
    SensorSample,
    st.from_regex(r"[a-z0-9_-]{1,32}", fullmatch=True),
    st.integers(0, (1 << 64) - 1),
    st.lists(st.floats(allow_nan=False, allow_infinity=False), min_size=1, max_size=16).map(tuple),
)


@given(sample_st)
def test_sensor_record_round_trips(s: SensorSample) -> None:
    assert decode_sensor_record(encode_sensor_record(s)) == s


@given(st.binary(max_size=600))
def test_sensor_record_garbage_is_a_decode_error(data: bytes) -> None:
    reason = "ok"
    try:
        assert isinstance(decode_sensor_record(data), SensorSample)
    except DecodeError as e:
        reason = e.reason
    assert reason in ("ok", "bad_sensor_record")


@given(sample_st, st.data())
def test_truncated_sensor_records_are_refused(s: SensorSample, data: st.DataObject) -> None:
    body = encode_sensor_record(s)
    cut = data.draw(st.integers(0, len(body) - 1))
    with pytest.raises(DecodeError):
        decode_sensor_record(body[:cut])


@pytest.mark.parametrize(
    "body",
    [
        {"version": 2, "sensor": "a", "t_ns": 1, "values": [1.0]},
        {"version": 1, "sensor": "A B", "t_ns": 1, "values": [1.0]},
        {"version": 1, "sensor": "a", "t_ns": -1, "values": [1.0]},
        {"version": 1, "sensor": "a", "t_ns": 1, "values": []},
        {"version": 1, "sensor": "a", "t_ns": 1, "values": ["x"]},
        {"version": 1, "sensor": "a", "t_ns": 1.5, "values": [1.0]},
        {"version": 1, "sensor": "a", "t_ns": 1, "values": [1.0], "extra": 1},
        [1, 2, 3],
    ],
)
def test_bad_sensor_records(body: Any) -> None:
    with pytest.raises(DecodeError) as info:
        decode_sensor_record(msgpack.packb(body))
    assert info.value.reason == "bad_sensor_record"


def test_session_capture_writes_sensor_records(tmp_path: Path) -> None:
    path = tmp_path / "s.pcapng"
    cap = SessionCapture(path)
    samples = [SensorSample("room", 1_000 + i, (20.0 + i, 0.5)) for i in range(5)]
    for s in samples:
        cap.sensor(s.t_ns, encode_sensor_record(s))
    cap.glove_read(2_000, b"\xff\x01\x02\x03\x04\x05")
    cap.close()
    with open_capture(path) as r:
        recs = list(r)
    back = [decode_sensor_record(r.data) for r in recs if r.linktype == LINKTYPE_USER2]
    assert back == samples
    assert len(recs) == 6


# -- the connection loop, bleak's client replaced at the seam ------------------------


class FakeClient:
    """What BleSensor uses of bleak.BleakClient; drives notifications or reads."""

    instances: ClassVar[list[FakeClient]] = []

    def __init__(self, device: Any, disconnected_callback: Any) -> None:
        self.device = device
        self.lost = disconnected_callback
        self.callback: Any = None
        self.reads = 0
        self.disconnected = False
        FakeClient.instances.append(self)

    async def connect(self) -> None:
        if self.device == "refuse":
            raise OSError("no adapter")

    async def start_notify(self, char: str, callback: Any) -> None:
        assert char == BASE["characteristic"]
        self.callback = callback

    async def read_gatt_char(self, char: str) -> bytes:
        self.reads += 1
        return struct.pack("<f", float(self.reads))

    async def disconnect(self) -> None:
        self.disconnected = True


async def _find(cfg: BleSensorConfig) -> str:
    return "device"


def test_notifications_become_samples_and_a_lost_link_reconnects() -> None:
    FakeClient.instances.clear()
    got: list[tuple[str, int, tuple[float, ...]]] = []

    async def main() -> BleSensor:
        s = BleSensor(
            sensor_config(backoff_initial_s=0.01, backoff_max_s=0.02),
            lambda *a: got.append(a),
            client_factory=FakeClient,
            find_device=_find,
        )
        task = asyncio.create_task(s.run())
        clients = FakeClient.instances
        await async_wait_until(
            lambda: clients and clients[0].callback is not None, what="notifications started"
        )
        c = clients[0]
        c.callback(None, bytearray(struct.pack("<ff", 1.5, 2.5)))
        c.callback(None, bytearray(b"\x00\x01"))  # not a whole sample: counted
        c.lost(c)  # the device went away: reconnect
        await async_wait_until(
            lambda: len(clients) >= 2 and clients[1].callback is not None, what="a reconnection"
        )
        clients[1].callback(None, bytearray(struct.pack("<f", 3.5)))
        s.stop()
        await asyncio.wait_for(task, 30)
        return s

    s = asyncio.run(asyncio.wait_for(main(), 60))
    assert [(i, v) for i, _, v in got] == [("room", (1.5,)), ("room", (2.5,)), ("room", (3.5,))]
    assert all(t > 0 for _, t, _ in got)
    c = s.counters
    assert (c["connects"], c["disconnects"], c["bad_length"], c["samples"]) == (2, 1, 1, 3)
    assert all(x.disconnected for x in FakeClient.instances)


def test_polled_reads_at_rate_hz() -> None:
    FakeClient.instances.clear()
    got: list[tuple[float, ...]] = []

    rate_hz, n = 50.0, 10

    async def main() -> float:
        s = BleSensor(
            sensor_config(rate_hz=rate_hz),
            lambda _i, _t, v: got.append(v),
            client_factory=FakeClient,
            find_device=_find,
        )
        t0 = time.monotonic()
        task = asyncio.create_task(s.run())
        await async_wait_until(lambda: len(got) >= n, what=f"{n} polled reads")
        elapsed = time.monotonic() - t0
        s.stop()
        await asyncio.wait_for(task, 30)
        return elapsed

    elapsed = asyncio.run(asyncio.wait_for(main(), 60))
    # Paced, not a busy loop: read k is due k periods after the first (deadlines
    # only ever move later), so n reads take at least n - 1 periods.
    assert elapsed >= (n - 1) / rate_hz - 1e-3  # (1 ms: timer resolution)
    assert got == [(float(i),) for i in range(1, len(got) + 1)]  # one sample per read


def test_failed_connections_are_counted_and_retried_until_stopped() -> None:
    async def refuse(cfg: BleSensorConfig) -> str:
        return "refuse"

    async def main() -> SensorSet:
        ss = SensorSet(
            [sensor_config(backoff_initial_s=0.01, backoff_max_s=0.02)],
            lambda *a: None,
            client_factory=FakeClient,
            find_device=refuse,
        )
        ss.start()
        await async_wait_until(
            lambda: ss.counters()["room_connect_failures"] >= 3, what="3 failed connections"
        )
        await ss.stop()
        return ss

    ss = asyncio.run(asyncio.wait_for(main(), 60))
    c = ss.counters()
    assert c["room_connect_failures"] >= 3 and c["room_connects"] == 0
    assert "no adapter" in (ss.sensors[0].last_error or "")
