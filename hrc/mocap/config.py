"""Configuration of the mocap sources (sim, Vicon, replay, none) and of occlusion filling.

Each source's config carries a ``kind`` literal, so a ``MocapConfig`` is a
tagged union that ``hrc.mocap.source.open_mocap_source`` dispatches on. Every
check raises ``ValueError`` naming the field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final, Literal

from hrc.fingers import FINGERS, N_FINGERS
from hrc.mocap.table import Z_UP

StreamMode = Literal["server_push", "client_pull", "client_pull_prefetch"]
STREAM_MODES: Final[tuple[str, ...]] = ("server_push", "client_pull", "client_pull_prefetch")


def _positive(name: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")


def _non_negative(name: str, value: float) -> None:
    if not (math.isfinite(value) and value >= 0):
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")


def _backoff(initial_s: float, max_s: float) -> None:
    _positive("backoff_initial_s", initial_s)
    _positive("backoff_max_s", max_s)
    if initial_s > max_s:
        raise ValueError(f"backoff_initial_s ({initial_s}) must not exceed backoff_max_s ({max_s})")


@dataclass(frozen=True, slots=True)
class SimMocapConfig:
    """A synthetic hand (``hrc.mocap.sim``): deterministic given ``seed``.

    ``noise_mm`` is the standard deviation of each coordinate's sensor noise;
    each marker starts an occlusion at ``occlusion_rate_hz`` on average
    (Poisson), lasting a uniform draw from ``occlusion_s`` = (min, max) seconds.
    """

    kind: Literal["sim"] = "sim"
    seed: int = 0
    rate_hz: float = 100.0
    noise_mm: float = 0.5
    occlusion_rate_hz: float = 0.5
    occlusion_s: tuple[float, float] = (0.02, 0.3)

    def __post_init__(self) -> None:
        _positive("rate_hz", self.rate_hz)
        _non_negative("noise_mm", self.noise_mm)
        _non_negative("occlusion_rate_hz", self.occlusion_rate_hz)
        lo, hi = self.occlusion_s
        if not (math.isfinite(hi) and 0 < lo <= hi):
            raise ValueError(f"occlusion_s must be (min, max) with 0 < min <= max, got {lo, hi}")


@dataclass(frozen=True, slots=True)
class ViconMocapConfig:
    """A Vicon system over the DataStream SDK (``vicon_dssdk``, installed by hand).

    ``markers`` are the glove subject's fingertip marker names, thumb..pinky;
    ``table_markers`` the table subject's corner markers in order around the
    table (``hrc.mocap.table``); ``table_subject=""`` reads no table markers
    (then the daemon config must give the ``[table]`` frame). ``up_axis`` is
    the world's up direction in the Vicon calibration. Lost connections are
    retried after ``backoff_initial_s``, doubling up to ``backoff_max_s``.
    """

    kind: Literal["vicon"] = "vicon"
    host: str = "localhost:801"
    subject: str = "glove2"
    markers: tuple[str, ...] = FINGERS
    table_subject: str = "table"
    table_markers: tuple[str, ...] = ("table1", "table2", "table3", "table4")
    stream_mode: StreamMode = "server_push"
    buffer_size: int = 10
    up_axis: tuple[float, float, float] = Z_UP
    backoff_initial_s: float = 0.25
    backoff_max_s: float = 5.0

    def __post_init__(self) -> None:
        if not self.host:
            raise ValueError("host must not be empty (e.g. 'localhost:801')")
        if not self.subject:
            raise ValueError("subject must not be empty")
        if len(self.markers) != N_FINGERS or not all(self.markers):
            raise ValueError(f"markers needs {N_FINGERS} non-empty names, got {self.markers!r}")
        if len(set(self.markers)) != N_FINGERS:
            raise ValueError(f"markers must be distinct, got {self.markers!r}")
        if len(self.table_markers) != 4 or not all(self.table_markers):
            raise ValueError(f"table_markers needs 4 non-empty names, got {self.table_markers!r}")
        if len(set(self.table_markers)) != 4:
            raise ValueError(f"table_markers must be distinct, got {self.table_markers!r}")
        if self.stream_mode not in STREAM_MODES:
            raise ValueError(f"stream_mode must be one of {STREAM_MODES}, got {self.stream_mode!r}")
        if isinstance(self.buffer_size, bool) or not (
            isinstance(self.buffer_size, int) and self.buffer_size >= 1
        ):
            raise ValueError(f"buffer_size must be an integer >= 1, got {self.buffer_size!r}")
        if len(self.up_axis) != 3 or not all(map(math.isfinite, self.up_axis)):
            raise ValueError(f"up_axis must be 3 finite numbers, got {self.up_axis!r}")
        if not any(self.up_axis):
            raise ValueError("up_axis must not be the zero vector")
        _backoff(self.backoff_initial_s, self.backoff_max_s)


@dataclass(frozen=True, slots=True)
class ReplayMocapConfig:
    """A recorded capture's mocap records (link type 148), other link types skipped.

    ``realtime=False`` replays as fast as possible; otherwise at recorded
    timing, ``speed`` times faster. ``refill=True`` rebuilds every sample from
    the raw observation the record carries (records without one are published
    as recorded), with the current table frame and occlusion filler.
    """

    capture_path: str
    kind: Literal["replay"] = "replay"
    realtime: bool = True
    speed: float = 1.0
    refill: bool = False

    def __post_init__(self) -> None:
        if not self.capture_path:
            raise ValueError("capture_path must not be empty")
        _positive("speed", self.speed)


@dataclass(frozen=True, slots=True)
class NoMocapConfig:
    """No motion capture: FRAMEs carry the MOCAP_NONE flag."""

    kind: Literal["none"] = "none"


MocapConfig = SimMocapConfig | ViconMocapConfig | ReplayMocapConfig | NoMocapConfig


@dataclass(frozen=True, slots=True)
class OcclusionConfig:
    """How occluded markers are filled (``hrc.mocap.occlusion.OcclusionFiller``).

    Up to ``horizon_s`` after its last sighting a marker is extrapolated, then
    held and reported LOST. ``window_s`` is the span of the velocity fit,
    ``damping_s`` the velocity's decay time constant (``None``: constant).
    """

    horizon_s: float = 0.1
    window_s: float = 0.07
    damping_s: float | None = 0.1

    def __post_init__(self) -> None:
        _non_negative("horizon_s", self.horizon_s)
        _positive("window_s", self.window_s)
        if self.damping_s is not None:
            _positive("damping_s", self.damping_s)
