"""A Vicon system through the DataStream SDK (``vicon_dssdk``), off the event loop.

The SDK's Python binding is not on PyPI; it ships with Vicon's DataStream SDK
installer and is imported only when ``run()`` starts, so hrc installs and
tests without it (``SDK_MISSING`` says how to install it).

The SDK blocks (``Connect``, and ``GetFrame`` waits for the server's next
frame in ServerPush mode), so each connection runs in a thread of its own:
it connects, checks that the configured subject and marker names exist,
then reads frames and hands each ``MarkerObservation`` to the loop with
``call_soon_threadsafe``. Filling, table mapping and callbacks all happen on
the loop's thread, in the shared pipeline. A frame is stamped with the host
monotonic clock the moment ``GetFrame`` returns. Lost connections and
missing subjects are retried with backoff (``ViconMocapConfig``).

Calls used, as the thesis used them: ``Connect``, ``EnableMarkerData``,
``SetStreamMode``, ``SetBufferSize``, ``GetFrame``, ``GetFrameNumber``,
``GetMarkerNames``, ``GetMarkerGlobalTranslation`` (-> ``((x, y, z),
occluded)``, mm, world frame) and ``Disconnect``.
"""

from __future__ import annotations

import asyncio
import contextlib
import importlib
import threading
import time
from collections.abc import Callable
from typing import Any, Final

import numpy as np

from hrc.errors import TransportError
from hrc.mocap.config import OcclusionConfig, ViconMocapConfig
from hrc.mocap.sample import MarkerObservation
from hrc.mocap.source import MocapSource, ObservationCallback, SampleCallback
from hrc.mocap.table import TableFrame

SDK_MODULE: Final = "vicon_dssdk.ViconDataStream"
SDK_MISSING: Final = (
    "the Vicon DataStream SDK's Python binding (vicon_dssdk) is not installed. It is not on"
    " PyPI: install Vicon's DataStream SDK, then pip-install the binding from its Python"
    " folder, e.g. pip install"
    ' "C:\\Program Files\\Vicon\\DataStream SDK\\Win64\\Python\\vicon_dssdk" on Windows,'
    " or the vicon_dssdk folder of the Linux SDK archive's Python directory on Linux"
    " (docs/mocap.md)"
)
#: ``ViconMocapConfig.stream_mode`` -> the SDK's ``Client.StreamMode`` member.
STREAM_MODE_NAMES: Final[dict[str, str]] = {
    "server_push": "EServerPush",
    "client_pull": "EClientPull",
    "client_pull_prefetch": "EClientPullPreFetch",
}
# How long stop() waits for a worker blocked in the SDK before leaving it behind.
_STOP_TIMEOUT_S: Final = 1.0
# Pause after GetFrame reports no frame, so a pull mode does not spin a core.
_NO_FRAME_SLEEP_S: Final = 0.001


def load_sdk() -> Any:
    """The ``ViconDataStream`` module, or ``TransportError(SDK_MISSING)``."""
    try:
        return importlib.import_module(SDK_MODULE)
    except ImportError as exc:
        raise TransportError(SDK_MISSING) from exc


def _marker_names(client: Any, subject: str) -> list[str]:
    # GetMarkerNames returns (marker, parent segment) pairs.
    return [str(entry[0]) for entry in client.GetMarkerNames(subject)]


def check_names(client: Any, config: ViconMocapConfig, *, need_table: bool) -> bool:
    """Whether the table markers can be read; ``TransportError`` for a missing glove marker.

    A missing table subject is an error only when ``need_table`` (no table
    frame was given): otherwise the table markers are simply not read.
    """
    try:
        names = _marker_names(client, config.subject)
    except Exception as exc:  # the SDK's exception types are not importable here
        raise TransportError(f"vicon: subject {config.subject!r} not found: {exc}") from exc
    missing = [m for m in config.markers if m not in names]
    if missing:
        raise TransportError(
            f"vicon: subject {config.subject!r} has no markers {missing} (it has {names})"
        )
    if not config.table_subject:
        return False
    try:
        table_names = _marker_names(client, config.table_subject)
    except Exception as exc:  # see above
        if need_table:
            raise TransportError(
                f"vicon: table subject {config.table_subject!r} not found: {exc}"
            ) from exc
        return False
    missing = [m for m in config.table_markers if m not in table_names]
    if missing and need_table:
        raise TransportError(
            f"vicon: table subject {config.table_subject!r} has no markers {missing}"
        )
    return not missing


def read_observation(
    client: Any, config: ViconMocapConfig, t_ns: int, *, read_table: bool
) -> MarkerObservation:
    """The current frame of ``client`` (after a successful ``GetFrame``) as an observation."""
    frame = int(client.GetFrameNumber()) & 0xFFFFFFFF
    world = np.zeros((len(config.markers), 3))
    visible = []
    for k, marker in enumerate(config.markers):
        xyz, occluded = client.GetMarkerGlobalTranslation(config.subject, marker)
        seen = not occluded
        visible.append(bool(seen))
        if seen:
            world[k] = xyz
    table = None
    if read_table:
        corners = []
        for marker in config.table_markers:
            xyz, occluded = client.GetMarkerGlobalTranslation(config.table_subject, marker)
            if occluded:
                break
            corners.append(xyz)
        else:
            table = np.asarray(corners, dtype=np.float64)
    return MarkerObservation(t_ns, frame, world, tuple(visible), table)


class ViconMocapSource(MocapSource):
    """Fingertip markers from a Vicon DataStream server (module docstring).

    ``client_factory`` makes the SDK client (default: ``ViconDataStream.Client``);
    tests pass a fake one.
    """

    name = "vicon"

    def __init__(
        self,
        config: ViconMocapConfig,
        *,
        table: TableFrame | None = None,
        occlusion: OcclusionConfig | None = None,
        on_sample: SampleCallback | None = None,
        on_observation: ObservationCallback | None = None,
        client_factory: Callable[[], Any] | None = None,
    ) -> None:
        if table is None and not config.table_subject:
            raise ValueError(
                "vicon: no table frame: give a [table] section or a table_subject to calibrate from"
            )
        super().__init__(
            table=table,
            occlusion=occlusion,
            on_sample=on_sample,
            on_observation=on_observation,
            up=config.up_axis,
            backoff_initial_s=config.backoff_initial_s,
            backoff_max_s=config.backoff_max_s,
        )
        self.config = config
        self._factory = client_factory
        self._c.update(no_frame=0)

    async def run(self) -> None:
        if self._factory is None:
            self._factory = load_sdk().Client  # raises TransportError(SDK_MISSING) at once
        await super().run()

    async def _stream(self) -> None:
        loop = asyncio.get_running_loop()
        done: asyncio.Future[None] = loop.create_future()
        quit_flag = threading.Event()
        worker = threading.Thread(
            target=self._work, args=(loop, done, quit_flag), name="hrc-vicon", daemon=True
        )
        worker.start()
        stopping = asyncio.ensure_future(self._stopping.wait())
        waiters: set[asyncio.Future[Any]] = {done, stopping}
        try:
            await asyncio.wait(waiters, return_when=asyncio.FIRST_COMPLETED)
        finally:
            quit_flag.set()
            stopping.cancel()
        if not done.done():
            try:  # the worker leaves after its current GetFrame
                await asyncio.wait_for(asyncio.shield(done), _STOP_TIMEOUT_S)
            except TimeoutError:
                self._error(f"vicon: worker still blocked in the SDK after {_STOP_TIMEOUT_S:g} s")
                return
        done.result()

    def _work(
        self,
        loop: asyncio.AbstractEventLoop,
        done: asyncio.Future[None],
        quit_flag: threading.Event,
    ) -> None:
        """The worker thread: one connection, until ``quit_flag`` or a failure."""
        error: BaseException | None = None
        client: Any = None
        cfg = self.config
        try:
            assert self._factory is not None
            client = self._factory()
            client.Connect(cfg.host)
            client.EnableMarkerData()
            client.SetStreamMode(getattr(client.StreamMode, STREAM_MODE_NAMES[cfg.stream_mode]))
            client.SetBufferSize(cfg.buffer_size)
            while not client.GetFrame():  # names are only known once a frame arrived
                if quit_flag.is_set():
                    return
                time.sleep(_NO_FRAME_SLEEP_S)
            read_table = check_names(client, cfg, need_table=self.pipeline.table is None)
            loop.call_soon_threadsafe(self._connected)
            while not quit_flag.is_set():
                if not client.GetFrame():
                    loop.call_soon_threadsafe(self._count, "no_frame")
                    time.sleep(_NO_FRAME_SLEEP_S)
                    continue
                t_ns = time.monotonic_ns()  # first: this is when the frame was read
                obs = read_observation(client, cfg, t_ns, read_table=read_table)
                loop.call_soon_threadsafe(self._deliver, obs)
        except TransportError as exc:
            error = exc
        except Exception as exc:  # noqa: BLE001 - the SDK's DataStreamException, among others
            error = TransportError(f"vicon {cfg.host}: {type(exc).__name__}: {exc}")
        finally:
            if client is not None:
                with contextlib.suppress(Exception):
                    client.Disconnect()
            with contextlib.suppress(RuntimeError):  # the loop may be closed already
                loop.call_soon_threadsafe(_settle, done, error)

    def _deliver(self, obs: MarkerObservation) -> None:
        # Frames the worker read before it saw stop() are not delivered after it.
        if not self._stopping.is_set():
            self._observe(obs)

    def _count(self, name: str) -> None:
        self._c[name] += 1


def _settle(done: asyncio.Future[None], error: BaseException | None) -> None:
    if done.done():
        return
    if error is None:
        done.set_result(None)
    else:
        done.set_exception(error)
