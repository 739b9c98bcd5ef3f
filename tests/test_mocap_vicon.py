"""The Vicon backend, against a fake SDK client.

``FakeClient`` is a test double of ``vicon_dssdk.ViconDataStream.Client``: the
Vicon DataStream SDK is not on PyPI and cannot be installed here, so it
implements just the calls ``hrc.mocap.vicon`` makes, with the SDK's return
shapes (``GetMarkerNames`` -> ``[(marker, parent)]``,
``GetMarkerGlobalTranslation`` -> ``((x, y, z), occluded)``, an exception for
unknown names and for a lost connection), fed by the synthetic hand.
"""

from __future__ import annotations

import asyncio
import sys
import threading
import time
from typing import Any

import numpy as np
import pytest
from conftest import WAIT_S, async_wait_until

from hrc.errors import TransportError
from hrc.fingers import FINGERS
from hrc.mocap.config import ViconMocapConfig
from hrc.mocap.sample import MocapSample
from hrc.mocap.sim import SIM_TABLE, GestureSchedule, SimHand
from hrc.mocap.vicon import SDK_MISSING, ViconMocapSource, check_names, load_sdk, read_observation
from hrc.wire.constants import MarkerState

TABLE = ("table1", "table2", "table3", "table4")


class FakeDataStreamError(Exception):
    """Stands for ``ViconDataStream.DataStreamException``."""


class FakeClient:
    """A Vicon server's view of the synthetic hand (module docstring)."""

    class StreamMode:
        EClientPull = "client_pull"
        EClientPullPreFetch = "client_pull_prefetch"
        EServerPush = "server_push"

    def __init__(
        self,
        hand: SimHand,
        *,
        frames: int = 10_000,
        period_s: float = 0.004,
        first_frame: int = 5000,
        subjects: dict[str, tuple[str, ...]] | None = None,
    ) -> None:
        self.hand = hand
        self.frames_left = frames
        self.period_s = period_s
        self.frame = first_frame - 1
        self.subjects = subjects if subjects is not None else {"glove2": FINGERS, "table": TABLE}
        self.calls: list[tuple[str, Any]] = []
        self.obs: Any = None
        self.connected = False

    def Connect(self, host: str) -> None:
        self.calls.append(("Connect", host))
        self.connected = True

    def EnableMarkerData(self) -> None:
        self.calls.append(("EnableMarkerData", None))

    def SetStreamMode(self, mode: str) -> None:
        self.calls.append(("SetStreamMode", mode))

    def SetBufferSize(self, n: int) -> None:
        self.calls.append(("SetBufferSize", n))

    def GetFrame(self) -> bool:
        if self.frames_left <= 0:
            raise FakeDataStreamError("Not connected")
        time.sleep(self.period_s)  # pacing, not a wait: ServerPush blocks until the next frame
        self.frames_left -= 1
        self.frame += 1
        self.obs = self.hand.observation((self.frame - 5000) * 0.01, self.frame)
        return True

    def GetFrameNumber(self) -> int:
        return self.frame

    def GetMarkerNames(self, subject: str) -> list[tuple[str, str]]:
        if subject not in self.subjects:
            raise FakeDataStreamError("InvalidSubjectName")
        return [(m, "hand") for m in self.subjects[subject]]

    def GetMarkerGlobalTranslation(
        self, subject: str, marker: str
    ) -> tuple[tuple[float, float, float], bool]:
        if marker not in self.subjects.get(subject, ()):
            raise FakeDataStreamError("InvalidMarkerName")
        if subject == "table":
            xyz = self.obs.table_markers[TABLE.index(marker)]
            return (float(xyz[0]), float(xyz[1]), float(xyz[2])), False
        k = FINGERS.index(marker)
        xyz = self.obs.world[k]
        return (float(xyz[0]), float(xyz[1]), float(xyz[2])), not self.obs.visible[k]

    def Disconnect(self) -> None:
        self.calls.append(("Disconnect", None))
        self.connected = False


def _hand(**kw: Any) -> SimHand:
    return SimHand(GestureSchedule.generate(3, 30.0), 3, **kw)


def test_missing_sdk_raises_one_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "vicon_dssdk", None)  # makes the import fail
    monkeypatch.delitem(sys.modules, "vicon_dssdk.ViconDataStream", raising=False)
    with pytest.raises(TransportError) as e:
        load_sdk()
    assert str(e.value) == SDK_MISSING
    assert "not on PyPI" in SDK_MISSING and "pip install" in SDK_MISSING
    source = ViconMocapSource(ViconMocapConfig())
    with pytest.raises(TransportError, match="not on PyPI"):
        asyncio.run(asyncio.wait_for(source.run(), WAIT_S))
    assert source.counters["reconnects"] == 0  # not retried: retrying cannot install it


def test_frame_to_observation() -> None:
    hand = _hand(occlusion_rate_hz=0.0)
    client = FakeClient(hand)
    client.GetFrame()
    client.obs = hand.observation(1.0, 5000)
    # Occlude the ring marker the way the SDK reports it.
    world = client.obs.world.copy()
    world[3] = 0.0
    client.obs = type(client.obs)(
        client.obs.t_ns, 5000, world, (True, True, True, False, True), client.obs.table_markers
    )
    cfg = ViconMocapConfig()
    obs = read_observation(client, cfg, 123, read_table=True)
    assert (obs.t_ns, obs.frame) == (123, 5000)
    assert obs.visible == (True, True, True, False, True)
    np.testing.assert_array_equal(obs.world, world)
    assert obs.table_markers is not None
    np.testing.assert_allclose(obs.table_markers, hand.table_markers(), atol=5.0)
    assert read_observation(client, cfg, 123, read_table=False).table_markers is None


def test_names_checked() -> None:
    cfg = ViconMocapConfig()
    client = FakeClient(_hand(), subjects={"glove2": FINGERS[:4]})
    with pytest.raises(TransportError, match=r"no markers \['pinky'\]"):
        check_names(client, cfg, need_table=False)
    client.subjects = {"glove2": FINGERS}
    assert check_names(client, cfg, need_table=False) is False  # no table subject: skip it
    with pytest.raises(TransportError, match="table subject 'table' not found"):
        check_names(client, cfg, need_table=True)
    client.subjects = {"other": FINGERS}
    with pytest.raises(TransportError, match="subject 'glove2' not found"):
        check_names(client, cfg, need_table=False)


def test_needs_a_table_from_somewhere() -> None:
    with pytest.raises(ValueError, match="no table frame"):
        ViconMocapSource(ViconMocapConfig(table_subject=""))
    ViconMocapSource(ViconMocapConfig(table_subject=""), table=SIM_TABLE)


def test_streams_off_the_loop_and_reconnects() -> None:
    """Two connections (the first drops after 40 frames); samples arrive on the loop's thread."""
    hand = _hand(occlusion_rate_hz=3.0)
    clients: list[FakeClient] = []

    def factory() -> FakeClient:
        clients.append(FakeClient(hand, frames=40 if not clients else 10_000))
        return clients[-1]

    got: list[MocapSample] = []
    threads: set[int] = set()

    def on_sample(s: MocapSample) -> None:
        threads.add(threading.get_ident())
        got.append(s)

    cfg = ViconMocapConfig(backoff_initial_s=0.01, backoff_max_s=0.05)
    source = ViconMocapSource(cfg, on_sample=on_sample, client_factory=factory)

    async def main() -> None:
        task = asyncio.create_task(source.run())
        await async_wait_until(lambda: len(got) >= 80, what="80 samples")
        source.stop()
        await asyncio.wait_for(task, WAIT_S)

    asyncio.run(asyncio.wait_for(main(), 2 * WAIT_S))
    # Stop is prompt: the worker left after its current GetFrame, not at the end of the
    # 40-second stream, and did not have to be abandoned in the SDK.
    assert clients[1].frames_left > 0 and not clients[1].connected
    assert "still blocked" not in (source.last_error or "")
    assert threads == {threading.get_ident()}
    c = source.counters
    assert (c["connects"], c["reconnects"]) == (2, 1)
    assert (
        source.last_error is not None and "FakeDataStreamError: Not connected" in source.last_error
    )
    assert clients[0].calls[:4] == [
        ("Connect", "localhost:801"),
        ("EnableMarkerData", None),
        ("SetStreamMode", "server_push"),
        ("SetBufferSize", 10),
    ]
    assert all(("Disconnect", None) in cl.calls for cl in clients)
    # Calibrated from the table markers: samples are table-frame fingertips.
    assert source.table is not None
    s = got[-1]
    truth = hand.truth_table((s.frame - 5000) * 0.01)
    seen = np.array([st is MarkerState.SEEN for st in s.states])
    np.testing.assert_allclose(s.positions_mm()[seen], truth[seen], atol=5.0)
    assert c["occluded_markers"] > 0


def test_missing_subject_is_retried_and_reported() -> None:
    hand = _hand()
    clients: list[FakeClient] = []

    def factory() -> FakeClient:
        clients.append(FakeClient(hand, subjects={"table": TABLE}))
        return clients[-1]

    source = ViconMocapSource(
        ViconMocapConfig(backoff_initial_s=0.01, backoff_max_s=0.02), client_factory=factory
    )

    async def main() -> None:
        task = asyncio.create_task(source.run())
        await async_wait_until(lambda: source.counters["reconnects"] >= 3, what="3 retries")
        source.stop()
        await asyncio.wait_for(task, WAIT_S)

    asyncio.run(asyncio.wait_for(main(), 2 * WAIT_S))
    assert source.counters["samples"] == 0 and source.counters["connects"] == 0
    assert source.last_error is not None and "subject 'glove2' not found" in source.last_error
