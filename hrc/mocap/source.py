"""Where mocap samples come from: one interface over the simulation, Vicon and replay.

Like ``hrc.glove.source``: a ``MocapSource`` is made from a config
(``open_mocap_source``), ``await source.run()`` works until ``stop()`` (or, for
a replay, the end of the capture), and ``counters`` says what happened.

Every backend hands its raw ``MarkerObservation``s to ``MocapSource._observe``,
which runs the one shared pipeline (``MocapPipeline``: world -> table frame ->
occlusion filling), keeps the newest sample in ``latest``, counts, measures
the rate and calls ``on_sample`` (on the event loop's thread). So every source
behaves the same, and a replay can be filled again exactly as live.

Failures while running (a lost Vicon connection, a server that is not up yet)
are retried with exponential backoff; the source stays up, counts
``reconnects`` and ``errors`` and says why in ``last_error``. An exception
raised by ``on_sample`` is the caller's bug and ends ``run()``.
"""

from __future__ import annotations

import asyncio
import contextlib
import importlib
import time
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Callable, Sequence
from typing import ClassVar, Final

from hrc.errors import TransportError
from hrc.mocap.config import MocapConfig, NoMocapConfig, OcclusionConfig
from hrc.mocap.occlusion import Filler, OcclusionFiller
from hrc.mocap.sample import MarkerObservation, MocapSample
from hrc.mocap.table import Z_UP, TableFrame
from hrc.wire.constants import MarkerState

SampleCallback = Callable[[MocapSample], None]
#: Sees every observation with the sample made from it (session captures record both).
ObservationCallback = Callable[[MarkerObservation, MocapSample], None]

_U32: Final = 1 << 32
_RATE_WINDOW_NS: Final = 1_000_000_000


def make_filler(config: OcclusionConfig) -> OcclusionFiller:
    return OcclusionFiller(config.horizon_s, window_s=config.window_s, damping_s=config.damping_s)


def apply_pipeline(obs: MarkerObservation, table: TableFrame, filler: Filler) -> MocapSample:
    """A raw observation as a sample: mapped to the table frame, occlusions filled."""
    filled, states = filler.fill(obs.t_ns, table.to_table(obs.world), obs.visible)
    return MocapSample.from_array(obs.t_ns, obs.frame, filled, states)


class MocapPipeline:
    """``apply_pipeline`` with table calibration, for one stream of observations.

    Without a ``table``, the first observation that carries all four table
    markers calibrates it (``TableFrame.from_markers`` with ``up``); until
    then observations give no sample (counted as ``uncalibrated``).
    """

    def __init__(
        self,
        table: TableFrame | None,
        occlusion: OcclusionConfig,
        *,
        up: Sequence[float] = Z_UP,
        filler: Filler | None = None,
    ) -> None:
        self.table = table
        self.up = tuple(up)
        self.filler: Filler = filler if filler is not None else make_filler(occlusion)
        #: Why the last calibration failed, if it did.
        self.table_error: str | None = None

    def reset(self) -> None:
        """A new stream (reconnect): occlusion history no longer applies."""
        self.filler.reset()

    def process(self, obs: MarkerObservation) -> MocapSample | None:
        if self.table is None:
            if obs.table_markers is None:
                return None
            try:
                self.table = TableFrame.from_markers(*obs.table_markers, up=self.up)
            except ValueError as exc:
                self.table_error = f"table calibration failed: {exc}"
                return None
            self.table_error = None
        return apply_pipeline(obs, self.table, self.filler)


class MocapSource(ABC):
    """A running supply of mocap samples (module docstring).

    Backends implement ``_stream()``: deliver observations with ``_observe``
    (or finished samples with ``_publish``) until ``_stopping`` is set, call
    ``_connected()`` once a connection works, return when done, and raise
    ``TransportError`` for a failure worth retrying.
    """

    #: Short name for logs and ``Hello.mocap_source``.
    name: ClassVar[str] = "mocap"

    def __init__(
        self,
        *,
        table: TableFrame | None = None,
        occlusion: OcclusionConfig | None = None,
        on_sample: SampleCallback | None = None,
        on_observation: ObservationCallback | None = None,
        up: Sequence[float] = Z_UP,
        backoff_initial_s: float = 0.25,
        backoff_max_s: float = 5.0,
    ) -> None:
        self.pipeline = MocapPipeline(table, occlusion or OcclusionConfig(), up=up)
        self._on_sample = on_sample
        self._on_observation = on_observation
        self._backoff = (backoff_initial_s, backoff_max_s)
        self._delay_s = backoff_initial_s
        self._stopping = asyncio.Event()
        self._latest: MocapSample | None = None
        self._latest_obs: MarkerObservation | None = None
        self._prev_frame: int | None = None
        self._arrivals: deque[int] = deque()
        self._running = False
        #: The last failure (connection, calibration, bad record), for logs.
        self.last_error: str | None = None
        self._c: dict[str, int] = dict.fromkeys(
            (
                "frames",
                "samples",
                "dropped",
                "occluded_markers",
                "extrapolated_markers",
                "lost_markers",
                "uncalibrated",
                "bad_table",
                "connects",
                "reconnects",
                "errors",
            ),
            0,
        )

    # -- public ------------------------------------------------------------------

    async def run(self) -> None:
        """Deliver samples until ``stop()`` (or the end of the input), retrying failures."""
        if self._running:
            raise RuntimeError(f"{self.name} source is already running")
        self._running = True
        try:
            while not self._stopping.is_set():
                try:
                    await self._stream()
                    return
                except TransportError as exc:
                    self._error(str(exc))
                if self._stopping.is_set():
                    return
                self._c["reconnects"] += 1
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(self._stopping.wait(), self._delay_s)
                self._delay_s = min(2 * self._delay_s, self._backoff[1])
                # A new connection is a new stream: old history and frame numbers do not apply.
                self.pipeline.reset()
                self._prev_frame = None
        finally:
            self._running = False

    def stop(self) -> None:
        """Ask ``run()`` to return soon; call from the loop's thread."""
        self._stopping.set()

    @property
    def latest(self) -> MocapSample | None:
        """The newest sample (table frame, filled), or ``None`` before the first."""
        return self._latest

    @property
    def latest_observation(self) -> MarkerObservation | None:
        """The newest raw observation the backend read."""
        return self._latest_obs

    @property
    def table(self) -> TableFrame | None:
        """The table frame in use (given, or calibrated from the table markers)."""
        return self.pipeline.table

    @property
    def counters(self) -> dict[str, int]:
        """A snapshot of the counters (names are stable, for logs and metrics)."""
        return dict(self._c)

    @property
    def rate_hz(self) -> float:
        """Samples per second over the last second (0 when none arrived in it)."""
        self._trim_arrivals(time.monotonic_ns())
        a = self._arrivals
        if len(a) < 2 or a[-1] == a[0]:
            return float(len(a))
        return (len(a) - 1) * 1e9 / (a[-1] - a[0])

    # -- for backends ------------------------------------------------------------

    @abstractmethod
    async def _stream(self) -> None:
        """One connection's worth of streaming (class docstring)."""

    def _connected(self) -> None:
        """A connection works: count it and reset the backoff."""
        self._c["connects"] += 1
        self._delay_s = self._backoff[0]

    def _error(self, message: str) -> None:
        self._c["errors"] += 1
        self.last_error = message

    def _observe(self, obs: MarkerObservation) -> MocapSample | None:
        """Run ``obs`` through the pipeline and publish the sample, if it makes one."""
        c = self._c
        c["frames"] += 1
        self._count_frame(obs.frame)
        self._latest_obs = obs
        c["occluded_markers"] += obs.visible.count(False)
        sample = self.pipeline.process(obs)
        if sample is None:
            if self.pipeline.table_error is not None:
                c["bad_table"] += 1
                self.last_error = self.pipeline.table_error
            else:
                c["uncalibrated"] += 1
            return None
        self._publish(sample, obs, counted=True)
        return sample

    def _publish(
        self, sample: MocapSample, obs: MarkerObservation | None = None, *, counted: bool = False
    ) -> None:
        """Make ``sample`` the newest and hand it on (``counted``: frame already counted)."""
        c = self._c
        if not counted:
            c["frames"] += 1
            self._count_frame(sample.frame)
        c["samples"] += 1
        c["extrapolated_markers"] += sample.states.count(MarkerState.EXTRAPOLATED)
        c["lost_markers"] += sample.states.count(MarkerState.LOST)
        self._latest = sample
        now = time.monotonic_ns()
        self._arrivals.append(now)
        self._trim_arrivals(now)
        if obs is not None and self._on_observation is not None:
            self._on_observation(obs, sample)
        if self._on_sample is not None:
            self._on_sample(sample)

    def _count_frame(self, frame: int) -> None:
        prev = self._prev_frame
        if prev is not None:
            gap = (frame - prev) % _U32
            # Frame numbers that go back (or jump absurdly) restart counting, not drops.
            if 1 < gap < _U32 // 2:
                self._c["dropped"] += gap - 1
        self._prev_frame = frame

    def _trim_arrivals(self, now: int) -> None:
        a = self._arrivals
        while a and now - a[0] > _RATE_WINDOW_NS:
            a.popleft()


# kind -> (module, class), imported on first use as python-can does for its
# interfaces: those modules import this one.
_BACKENDS: Final[dict[str, tuple[str, str]]] = {
    "sim": ("hrc.mocap.sim", "SimMocapSource"),
    "vicon": ("hrc.mocap.vicon", "ViconMocapSource"),
    "replay": ("hrc.mocap.replay", "ReplayMocapSource"),
}


def open_mocap_source(
    config: MocapConfig,
    *,
    table: TableFrame | None,
    occlusion: OcclusionConfig,
    on_sample: SampleCallback | None = None,
    on_observation: ObservationCallback | None = None,
) -> MocapSource | None:
    """The source ``config.kind`` names: ``"sim"``, ``"vicon"``, ``"replay"`` (``"none"``: None).

    ``table=None`` calibrates the table frame from the first observation that
    carries the table markers (sim, Vicon with a ``table_subject``).
    """
    if isinstance(config, NoMocapConfig):
        return None
    kind = getattr(config, "kind", None)
    if not isinstance(kind, str) or kind not in _BACKENDS:
        raise ValueError(f"unknown mocap source kind {kind!r} (expected sim, vicon, replay, none)")
    module, name = _BACKENDS[kind]
    source = getattr(importlib.import_module(module), name)(
        config, table=table, occlusion=occlusion, on_sample=on_sample, on_observation=on_observation
    )
    assert isinstance(source, MocapSource)
    return source


__all__ = [
    "MocapPipeline",
    "MocapSource",
    "ObservationCallback",
    "SampleCallback",
    "apply_pipeline",
    "make_filler",
    "open_mocap_source",
]
