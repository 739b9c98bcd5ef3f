"""Filling occluded fingertip markers, and the fillers it is measured against.

A marker the cameras lose (a finger behind the hand, a closed fist) still
needs a position in every FRAME. A ``Filler`` takes each frame's table-frame
positions and visibility and returns a position and a ``MarkerState`` for
every finger:

* ``OcclusionFiller`` (ours): per marker, a least-squares line through the
  visible samples of the last ``window_s`` (70 ms: 7 samples at 100 Hz), so
  the velocity is estimated over several samples and sensor noise averages
  out instead of being multiplied by the extrapolation time. While occluded
  for at most ``horizon_s`` the marker follows that line from the fitted
  position at its last sighting (EXTRAPOLATED); the velocity decays with time
  constant ``damping_s`` (hands decelerate: a reach ends, a wave turns), which
  bounds the overshoot when the motion stops or reverses. Beyond the horizon
  the last estimate is held (LOST).
* ``HoldFiller``: the last seen position (EXTRAPOLATED up to the horizon,
  then LOST).
* ``ThesisFiller``: the thesis' method (Source Code 2), defects included.

None of them invents a position for a marker that has never been seen: it is
LOST at (0, 0, 0), as the thesis sent it. docs/mocap.md has the measured
comparison (``fill_error_report``).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np
import numpy.typing as npt

from hrc.fingers import N_FINGERS
from hrc.mocap.sample import MarkerObservation
from hrc.mocap.table import TableFrame
from hrc.wire.constants import MarkerState

Array = npt.NDArray[np.float64]
Filled = tuple[Array, tuple[MarkerState, ...]]

DEFAULT_HORIZON_S: Final[float] = 0.1
DEFAULT_WINDOW_S: Final[float] = 0.03
DEFAULT_DAMPING_S: Final[float] = 0.1
# Samples kept per marker whatever the rate (a 1 kHz system fills a 70 ms window).
_MAX_HISTORY: Final = 128
_ZERO: Final = np.zeros(3)


def _checked(positions: npt.ArrayLike, visible: Sequence[bool]) -> Array:
    p = np.asarray(positions, dtype=np.float64)
    if p.shape != (N_FINGERS, 3) or len(visible) != N_FINGERS:
        raise ValueError(f"need ({N_FINGERS}, 3) positions and {N_FINGERS} visibility flags")
    return p


class Filler(ABC):
    """Per-frame occlusion filling (module docstring). Not thread-safe: one per stream."""

    @abstractmethod
    def fill(self, t_ns: int, positions: npt.ArrayLike, visible: Sequence[bool]) -> Filled:
        """Positions (5, 3) and states for the frame at ``t_ns``.

        ``positions`` are table-frame mm; rows of markers not ``visible`` are ignored.
        Visible markers come back unchanged and SEEN.
        """

    @abstractmethod
    def reset(self) -> None:
        """Forget every marker (a new stream: after a reconnect, at a replay's start)."""


class _Track:
    """One marker's recent sightings and its current gap."""

    __slots__ = ("anchor", "estimate", "hist_p", "hist_t", "last_seen", "ref", "velocity")

    def __init__(self) -> None:
        self.hist_t: deque[float] = deque(maxlen=_MAX_HISTORY)
        self.hist_p: deque[Array] = deque(maxlen=_MAX_HISTORY)
        self.last_seen: float | None = None
        # Set at a gap's first frame, kept for the whole gap: the line fit
        # (position at the last sighting, velocity) and the frame of the last
        # sighting (all markers' positions and visibility) for pattern filling.
        self.anchor: Array | None = None
        self.velocity: Array = _ZERO
        self.ref: tuple[Array, tuple[bool, ...]] | None = None
        self.estimate: Array = _ZERO


def _line_fit(ts: Sequence[float], ps: Sequence[Array], at: float) -> tuple[Array, Array]:
    """Least-squares line through (ts, ps): its value at ``at`` and its slope (mm/s)."""
    t = np.fromiter(ts, dtype=np.float64, count=len(ts))
    p = np.stack(ps)
    if len(t) < 2:
        return p[-1].copy(), _ZERO
    tm = t.mean()
    tc = t - tm
    sxx = float(tc @ tc)
    if sxx <= 1e-12:
        return p.mean(axis=0), _ZERO
    pm = p.mean(axis=0)
    v: Array = tc @ (p - pm) / sxx
    value: Array = pm + v * (at - tm)
    return value, v


class OcclusionFiller(Filler):
    """Pattern filling from the other fingertips, else damped line extrapolation.

    While a marker is occluded, the markers that were seen both at its last
    sighting and now ("donors") say how the hand moved since: the estimate is
    the last sighting plus their mean displacement (``pattern=True``; what
    Vicon Nexus calls a pattern fill). Without a donor (the whole hand hidden),
    the marker follows a least-squares line through its own sightings of the
    last ``window_s``, from the fitted position at its last sighting, with the
    velocity decaying with time constant ``damping_s`` (``None``: constant).
    Up to ``horizon_s`` after the last sighting the marker is EXTRAPOLATED;
    after that the last estimate is held and it is LOST.
    """

    def __init__(
        self,
        horizon_s: float = DEFAULT_HORIZON_S,
        *,
        window_s: float = DEFAULT_WINDOW_S,
        damping_s: float | None = DEFAULT_DAMPING_S,
        pattern: bool = True,
    ) -> None:
        if not (math.isfinite(horizon_s) and horizon_s >= 0):
            raise ValueError(f"horizon_s must be >= 0, got {horizon_s}")
        if not (math.isfinite(window_s) and window_s > 0):
            raise ValueError(f"window_s must be positive, got {window_s}")
        if damping_s is not None and not (math.isfinite(damping_s) and damping_s > 0):
            raise ValueError(f"damping_s must be positive or None, got {damping_s}")
        self.horizon_s = horizon_s
        self.window_s = window_s
        self.damping_s = damping_s
        self.pattern = pattern
        self.reset()

    def reset(self) -> None:
        self._tracks = [_Track() for _ in range(N_FINGERS)]
        self._prev: tuple[Array, tuple[bool, ...]] | None = None

    def _travel(self, dt: float) -> float:
        """How far (in seconds of the fitted velocity) the line estimate moves after ``dt``."""
        tau = self.damping_s
        if tau is None:
            return dt
        return tau * -math.expm1(-dt / tau)

    def _seen(self, tr: _Track, t: float, p: Array) -> None:
        if tr.hist_t and t < tr.hist_t[-1]:
            tr.hist_t.clear()  # time went back (a new stream): old samples mislead
            tr.hist_p.clear()
        tr.hist_t.append(t)
        tr.hist_p.append(p.copy())
        while t - tr.hist_t[0] > self.window_s:
            tr.hist_t.popleft()
            tr.hist_p.popleft()
        tr.last_seen, tr.anchor, tr.ref = t, None, None

    def _estimate(self, k: int, tr: _Track, t: float, p: Array, visible: Sequence[bool]) -> Array:
        assert tr.last_seen is not None
        if tr.anchor is None:  # the gap's first frame
            tr.anchor, tr.velocity = _line_fit(tr.hist_t, tr.hist_p, tr.last_seen)
            prev = self._prev
            tr.ref = prev if prev is not None and prev[1][k] else None
        if self.pattern and tr.ref is not None:
            ref_p, ref_vis = tr.ref
            donors = [j for j in range(N_FINGERS) if j != k and ref_vis[j] and visible[j]]
            if donors:
                moved: Array = ref_p[k] + (p[donors] - ref_p[donors]).mean(axis=0)
                return moved
        dt = max(0.0, t - tr.last_seen)
        est: Array = tr.anchor + tr.velocity * self._travel(dt)
        return est

    def fill(self, t_ns: int, positions: npt.ArrayLike, visible: Sequence[bool]) -> Filled:
        p = _checked(positions, visible)
        t = t_ns / 1e9
        out = np.empty((N_FINGERS, 3))
        states: list[MarkerState] = []
        for k, tr in enumerate(self._tracks):
            if visible[k]:
                self._seen(tr, t, p[k])
                out[k] = p[k]
                states.append(MarkerState.SEEN)
            elif tr.last_seen is None:
                out[k] = _ZERO
                states.append(MarkerState.LOST)
            elif t - tr.last_seen <= self.horizon_s:
                tr.estimate = self._estimate(k, tr, t, p, visible)
                out[k] = tr.estimate
                states.append(MarkerState.EXTRAPOLATED)
            else:
                if tr.anchor is None:  # a gap longer than the horizon from its first frame
                    tr.estimate = self._estimate(k, tr, tr.last_seen + self.horizon_s, p, visible)
                out[k] = tr.estimate
                states.append(MarkerState.LOST)
        self._prev = (p.copy(), tuple(bool(v) for v in visible))
        return out, tuple(states)


class HoldFiller(Filler):
    """The last seen position: EXTRAPOLATED up to ``horizon_s``, then LOST."""

    def __init__(self, horizon_s: float = DEFAULT_HORIZON_S) -> None:
        if not (math.isfinite(horizon_s) and horizon_s >= 0):
            raise ValueError(f"horizon_s must be >= 0, got {horizon_s}")
        self.horizon_s = horizon_s
        self._last: list[tuple[float, Array] | None] = [None] * N_FINGERS

    def reset(self) -> None:
        self._last = [None] * N_FINGERS

    def fill(self, t_ns: int, positions: npt.ArrayLike, visible: Sequence[bool]) -> Filled:
        p = _checked(positions, visible)
        t = t_ns / 1e9
        out = np.empty((N_FINGERS, 3))
        states: list[MarkerState] = []
        for k in range(N_FINGERS):
            last = self._last[k]
            if visible[k]:
                self._last[k] = (t, p[k].copy())
                out[k] = p[k]
                states.append(MarkerState.SEEN)
            elif last is None:
                out[k] = _ZERO
                states.append(MarkerState.LOST)
            else:
                out[k] = last[1]
                fresh = t - last[0] <= self.horizon_s
                states.append(MarkerState.EXTRAPOLATED if fresh else MarkerState.LOST)
        return out, tuple(states)


# The thesis' record length: "maintains the record length at 200", really 15.
_THESIS_RECORD: Final = 15


class _ThesisRecord:
    """``record[markerName]`` of Source Code 2 for one marker.

    Only the x list is trimmed; y and z grow for the whole session. Their
    ``sum(np.diff(...))`` telescopes to last - first, so only those are kept
    (the same value, without the unbounded list).
    """

    __slots__ = ("n_yz", "x", "yz_first", "yz_last")

    def __init__(self) -> None:
        self.x: list[float] = []
        self.yz_first: tuple[float, float] = (0.0, 0.0)
        self.yz_last: tuple[float, float] = (0.0, 0.0)
        self.n_yz = 0

    def append(self, pos: Sequence[float]) -> None:
        x, y, z = (float(v) for v in pos)
        if not self.x:
            # "duplicates the initial position so there will always be two positions"
            self.x += [x, x]
            self.yz_first = (y, z)
            self.n_yz = 2
        elif len(self.x) == _THESIS_RECORD:
            # pop(0), pop(1), pop(2) of the x list only: three entries, not one.
            self.x.pop(0)
            self.x.pop(1)
            self.x.pop(2)
            self.x.append(x)
            self.n_yz += 1
        else:
            self.x.append(x)
            self.n_yz += 1
        self.yz_last = (y, z)

    def velocity(self) -> tuple[float, float, float]:
        """Per-read velocity: sum of diffs over the *x* list's length, below 1 zeroed."""
        n = len(self.x)
        raw = (
            (self.x[-1] - self.x[0]) / n,
            (self.yz_last[0] - self.yz_first[0]) / n,
            (self.yz_last[1] - self.yz_first[1]) / n,
        )
        vx, vy, vz = (v if v >= 1 else 0 for v in raw)  # negative velocities vanish
        return float(vx), float(vy), float(vz)


class ThesisFiller(Filler):
    """Source Code 2's occlusion filler, reproduced with its defects (FIELD-NOTES section 2).

    Each read of an occluded marker adds the "average velocity" (the sum of
    the record's diffs divided by the x record's length: per read, not per
    second) to the last recorded position; components below 1 mm per read,
    negative ones included, are zeroed; the extrapolated position is recorded
    as if it had been measured; only the x record is trimmed (three entries
    at a time, at 15), so y and z average over the whole session. A marker
    never seen is sent as (0, 0, 0), and those zeros enter its record. There is
    no horizon: occluded markers are EXTRAPOLATED for as long as they stay
    occluded (LOST only before the first sighting). Run once per mocap frame.
    """

    def __init__(self) -> None:
        self._rec = [_ThesisRecord() for _ in range(N_FINGERS)]
        self._seen = [False] * N_FINGERS

    def reset(self) -> None:
        self._rec = [_ThesisRecord() for _ in range(N_FINGERS)]
        self._seen = [False] * N_FINGERS

    def fill(self, t_ns: int, positions: npt.ArrayLike, visible: Sequence[bool]) -> Filled:
        p = _checked(positions, visible)
        out = np.empty((N_FINGERS, 3))
        states: list[MarkerState] = []
        for k, rec in enumerate(self._rec):
            if visible[k]:
                pos = tuple(float(v) for v in p[k])
                self._seen[k] = True
                states.append(MarkerState.SEEN)
            elif not rec.x:
                pos = (0.0, 0.0, 0.0)
                states.append(MarkerState.LOST)
            else:
                vx, vy, vz = rec.velocity()
                pos = (rec.x[-1] + vx, rec.yz_last[0] + vy, rec.yz_last[1] + vz)
                states.append(MarkerState.EXTRAPOLATED if self._seen[k] else MarkerState.LOST)
            rec.append(pos)
            out[k] = pos
        return out, tuple(states)


# -- measuring fillers ----------------------------------------------------------


@dataclass(frozen=True, slots=True)
class FillError:
    """How far a filler's estimates were from the truth on occluded frames (mm).

    ``rms_mm``/``p95_mm``/``max_mm`` cover the marker-frames occluded for at
    most the horizon (what a receiver sees as EXTRAPOLATED), ``n`` of them;
    ``rms_all_mm`` every occluded marker-frame after the marker's first
    sighting, ``n_all`` of them.
    """

    rms_mm: float
    p95_mm: float
    max_mm: float
    n: int
    rms_all_mm: float
    n_all: int

    def as_dict(self) -> dict[str, float | int]:
        return {
            "rms_mm": self.rms_mm,
            "p95_mm": self.p95_mm,
            "max_mm": self.max_mm,
            "n": self.n,
            "rms_all_mm": self.rms_all_mm,
            "n_all": self.n_all,
        }


def _rms(e: Array) -> float:
    return float(np.sqrt(np.mean(e * e))) if len(e) else 0.0


def fill_error_report(
    observations: Sequence[MarkerObservation],
    truth_world: npt.ArrayLike,
    fillers: Mapping[str, Filler],
    *,
    table: TableFrame | None = None,
    horizon_s: float = DEFAULT_HORIZON_S,
) -> dict[str, FillError]:
    """Run each filler over ``observations`` and score it against ``truth_world``.

    ``truth_world`` is (T, 5, 3), the noise-free world positions at each
    observation (``SimHand.truth``). Both are mapped with ``table`` first, as
    the pipeline does (so the thesis' per-axis threshold sees table axes).
    Each filler is ``reset()`` before its run.
    """
    truth = np.asarray(truth_world, dtype=np.float64)
    if truth.shape != (len(observations), N_FINGERS, 3):
        raise ValueError(f"truth must be ({len(observations)}, {N_FINGERS}, 3), got {truth.shape}")
    frame = table or TableFrame.identity()
    truth_t = frame.to_table(truth)
    measured = [frame.to_table(o.world) for o in observations]
    # Which marker-frames count, and whether within the horizon: the same for every filler.
    last_seen: list[float | None] = [None] * N_FINGERS
    scored: list[tuple[int, int, bool]] = []
    for i, o in enumerate(observations):
        t = o.t_ns / 1e9
        for k in range(N_FINGERS):
            if o.visible[k]:
                last_seen[k] = t
            elif (seen := last_seen[k]) is not None:
                scored.append((i, k, t - seen <= horizon_s + 1e-9))
    within = np.array([w for _, _, w in scored], dtype=bool)
    report: dict[str, FillError] = {}
    for name, filler in fillers.items():
        filler.reset()
        est = np.empty_like(truth_t)
        for i, o in enumerate(observations):
            est[i], _states = filler.fill(o.t_ns, measured[i], o.visible)
        errors = np.array([float(np.linalg.norm(est[i, k] - truth_t[i, k])) for i, k, _ in scored])
        inside = errors[within] if len(errors) else errors
        report[name] = FillError(
            rms_mm=_rms(inside),
            p95_mm=float(np.percentile(inside, 95)) if len(inside) else 0.0,
            max_mm=float(inside.max()) if len(inside) else 0.0,
            n=len(inside),
            rms_all_mm=_rms(errors),
            n_all=len(errors),
        )
    return report
