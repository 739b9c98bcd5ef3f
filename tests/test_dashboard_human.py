"""The human daemon's dashboard, end to end without a browser: a simulated glove
and hand plus one BLE sensor (bleak's client replaced at the seam), the page and
its assets, the WebSocket pushes, the CSV export of the glove and sensor streams,
the session capture download (with its link-type-149 sensor records), and the
errors for a bad request."""

from __future__ import annotations

import asyncio
import csv
import io
import json
import struct
from pathlib import Path
from typing import Any

import aiohttp
from conftest import WAIT_S, free_port
from test_sensors import BASE, FakeClient

from hrc.capture import open_capture
from hrc.capture.linktype import LINKTYPE_USER0, LINKTYPE_USER2
from hrc.dashboard.config import DashboardConfig
from hrc.human.config import HumanConfig, NetworkConfig, SimGloveConfig
from hrc.human.daemon import HumanDaemon
from hrc.human.sensor_record import decode_sensor_record
from hrc.human.sensors import BleSensorConfig, SensorSet
from hrc.mocap.config import SimMocapConfig


class PairClient(FakeClient):
    """A sensor of two floats: (read number, 50.0)."""

    async def read_gatt_char(self, char: str) -> bytes:
        self.reads += 1
        return struct.pack("<ff", float(self.reads), 50.0)


async def _find(cfg: BleSensorConfig) -> str:
    return "device"


STREAMS = {"pressure", "fingertips", "sensor.room", "link"}


def _rows(text: str) -> int:
    return len(list(csv.DictReader(io.StringIO(text))))


async def _session(tmp_path: Path) -> dict[str, Any]:
    sensor = BleSensorConfig(**{**BASE, "format": "<ff", "values": ("t", "rh"), "rate_hz": 20.0})
    cfg = HumanConfig(
        network=NetworkConfig(bind_port=free_port()),
        glove=SimGloveConfig(seed=3),
        mocap=SimMocapConfig(),
        dashboard=DashboardConfig(enabled=True, bind="127.0.0.1:0", display_hz=20.0),
        sensors=(sensor,),
    )
    d = HumanDaemon(cfg, capture_path=str(tmp_path / "session.pcapng"))
    d.sensors = SensorSet(cfg.sensors, d.on_sensor, client_factory=PairClient, find_device=_find)
    task = asyncio.create_task(d.run())
    out: dict[str, Any] = {"daemon": d}
    try:
        await asyncio.wait_for(d.ready.wait(), WAIT_S)
        url = d.dashboard_url
        async with aiohttp.ClientSession() as http:
            for path in ("", "static/app.js", "static/style.css"):
                async with http.get(url + path) as r:
                    assert r.status == 200, path
            async with http.get(url + "static/../../config.py") as r:
                out["traversal"] = r.status
            ws = await http.ws_connect(url + "ws")
            hello = json.loads((await ws.receive(timeout=WAIT_S)).data)
            # Pushes until every stream has shown up in one (each push is bounded).
            pushes: list[dict[str, Any]] = []
            while not {n for p in pushes for n in p["rows"]} >= STREAMS:
                assert len(pushes) < 1000, "a stream never showed up in the pushes"
                pushes.append(json.loads((await ws.receive(timeout=WAIT_S)).data))
            await ws.close()
            out["hello"], out["pushes"] = hello, pushes

            async def export() -> bool:
                for name in ("pressure", "sensor.room", "fingertips", "link"):
                    params = {"stream": name, "minutes": "1"}
                    async with http.get(url + "api/csv", params=params) as r:
                        assert r.status == 200 and r.content_type == "text/csv", name
                        assert "attachment" in r.headers["Content-Disposition"]
                        out[name] = await r.text()
                return _rows(out["pressure"]) > 20 and _rows(out["sensor.room"]) >= 5

            # Export until the history holds enough (> 20 glove frames, 5 sensor reads).
            end = asyncio.get_running_loop().time() + WAIT_S
            while not await export():
                assert asyncio.get_running_loop().time() < end, "the history did not fill"
                await asyncio.sleep(0.05)  # between polls, not a wait for time to pass
            async with http.get(url + "api/csv", params={"stream": "nope"}) as r:
                out["unknown"] = (r.status, await r.json())
            async with http.get(url + "api/csv", params={"stream": "link", "minutes": "x"}) as r:
                out["bad_minutes"] = r.status
            async with http.get(url + "api/capture") as r:
                assert r.status == 200
                (tmp_path / "download.pcapng").write_bytes(await r.read())
    finally:
        d.stop()
        await asyncio.wait_for(task, WAIT_S)
    return out


def test_human_dashboard_streams_exports_and_serves_the_capture(tmp_path: Path) -> None:
    FakeClient.instances.clear()
    out = asyncio.run(asyncio.wait_for(_session(tmp_path), 4 * WAIT_S))
    hello = out["hello"]
    assert hello["side"] == "human" and hello["capture"] is True
    assert set(hello["streams"]) == {"pressure", "fingertips", "sensor.room", "link"}
    assert hello["streams"]["sensor.room"]["columns"] == ["t", "rh"]
    pushes = out["pushes"]
    assert all(p["type"] == "push" for p in pushes)
    got = {n for p in pushes for n in p["rows"]}
    assert got >= STREAMS
    assert pushes[-1]["state"]["status"]["glove_rate_hz"] > 0

    pressure = list(csv.DictReader(io.StringIO(out["pressure"])))
    assert len(pressure) > 20
    assert all(0 <= int(r[f]) <= 255 for r in pressure for f in ("thumb", "pinky"))
    # The sensor channel: the fake device's reads 1, 2, 3, ... (two floats each).
    sensor = list(csv.DictReader(io.StringIO(out["sensor.room"])))
    assert len(sensor) >= 5
    reads = [float(r["t"]) for r in sensor]
    assert reads == [float(i) for i in range(1, len(reads) + 1)]
    assert out["unknown"][0] == 404 and "sensor.room" in out["unknown"][1]["error"]
    assert out["bad_minutes"] == 400 and out["traversal"] == 404

    # The downloaded capture holds the glove reads and the sensor samples.
    with open_capture(tmp_path / "download.pcapng") as r:
        recs = list(r)
    samples = [decode_sensor_record(x.data) for x in recs if x.linktype == LINKTYPE_USER2]
    assert any(x.linktype == LINKTYPE_USER0 for x in recs)
    assert samples and [s.values[0] for s in samples] == [
        float(i) for i in range(1, len(samples) + 1)
    ]
    assert all(s.sensor == "room" for s in samples)
    assert out["daemon"].status_counters()["sensor_room_samples"] >= len(sensor)
