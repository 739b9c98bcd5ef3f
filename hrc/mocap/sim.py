"""A synthetic hand over a table: fingertip markers, occlusions and matching glove pressures.

``GestureSchedule`` is what the person does: back-to-back segments of
``stand`` (resting near a home position with a little drift), ``wave`` (hand
raised, fingers up, swinging side to side at 1-3 Hz) and ``grab`` (reach to an
object on the table, fingers close on it and press, hold, release, return).
``GestureSchedule.generate(seed, duration_s)`` draws one person (hand size,
grip strength) and a random sequence of gestures; ``label_at(t)`` is the
ground-truth gesture and ``glove_script()`` the pressures the glove reads
during the same motion (grab presses, some fingers saturating at 255; wave
and stand stay low), for ``hrc.glove.emulator.GloveEmulator``.

``SimHand`` moves the fingertips through the schedule in the mocap world
frame (a table turned 25 deg about the vertical and off the world origin, so
table calibration matters), adds sensor noise and occlusions (each marker
disappears for 20-300 ms, starting at a given rate per second of
visibility). ``SimHand.observation(t, frame)`` is a pure function of its
arguments; ``SimMocapSource`` streams observations on the event loop at
``rate_hz`` with absolute deadlines, through the shared pipeline.

Every draw is seeded: the same seeds give the same motion, noise, occlusions
and pressures.
"""

from __future__ import annotations

import asyncio
import bisect
import math
import random
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Final, Literal, get_args

import numpy as np
import numpy.typing as npt

from hrc.fingers import N_FINGERS
from hrc.glove.message import NOMINAL_PERIOD_S, Pressures
from hrc.mocap.config import OcclusionConfig, SimMocapConfig
from hrc.mocap.sample import MarkerObservation
from hrc.mocap.source import MocapSource, ObservationCallback, SampleCallback
from hrc.mocap.table import TableFrame

Array = npt.NDArray[np.float64]
Gesture = Literal["stand", "wave", "grab"]
GESTURES: Final[tuple[str, ...]] = get_args(Gesture)

#: Table size (x by y, mm) and its corner markers table1..table4 in the table
#: frame, counter-clockwise seen from above; the person stands at -y.
TABLE_SIZE_MM: Final = (1200.0, 800.0)
_HX, _HY = TABLE_SIZE_MM[0] / 2, TABLE_SIZE_MM[1] / 2
TABLE_CORNERS_MM: Final = np.array(
    [[-_HX, -_HY, 0.0], [_HX, -_HY, 0.0], [_HX, _HY, 0.0], [-_HX, _HY, 0.0]]
)
#: Where the sim puts the table in the mocap world: 25 deg about +Z, off origin.
SIM_TABLE: Final = TableFrame.from_arrays(
    (1500.0, 400.0, 740.0),
    (
        (math.cos(math.radians(25)), math.sin(math.radians(25)), 0.0),
        (-math.sin(math.radians(25)), math.cos(math.radians(25)), 0.0),
        (0.0, 0.0, 1.0),
    ),
)

#: Resting palm centre, table frame (mm): near the person's edge, 30 mm up.
HOME_MM: Final = np.array([0.0, -250.0, 30.0])
# Fingertips relative to the palm centre of an open, flat hand (palm down,
# fingers towards +y), for hand_scale 1; and the point a grasp closes onto.
_TIPS: Final = np.array(
    [
        [-60.0, 35.0, -10.0],
        [-30.0, 90.0, -15.0],
        [-5.0, 100.0, -15.0],
        [20.0, 92.0, -15.0],
        [42.0, 75.0, -12.0],
    ]
)
_GRASP_POINT: Final = np.array([-10.0, 70.0, -30.0])
# A closed hand: fingertips move this share of the way to the grasp point.
_CLOSE_SHARE: Final = 0.75
# Palm above and behind the object centre when grasping it.
_GRASP_PALM_OFFSET: Final = np.array([0.0, -70.0, 70.0])
# Grab phases at speed 1 (s): reach, close, release, return; the hold takes the rest.
_GRAB_PHASES_S: Final = (0.8, 0.3, 0.25, 0.8)
_WAVE_LIFT_MM: Final = np.array([0.0, 80.0, 280.0])
_WAVE_RAMP_S: Final = 0.5
_WAVE_MAX_SPEED_MM_S: Final = 1200.0
# Glove: per-finger share of the grip (thumb, index, middle press hardest).
_GRIP_GAINS: Final = (1.0, 1.0, 0.9, 0.7, 0.5)
_FULL_SCALE: Final = 260.0


def _minjerk(u: float) -> float:
    u = min(1.0, max(0.0, u))
    return u * u * u * (10 - 15 * u + 6 * u * u)


def _rot_x(a: float) -> Array:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rot_y(a: float) -> Array:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


@dataclass(frozen=True, slots=True)
class Segment:
    """One gesture of a schedule, from ``start_s`` for ``duration_s`` seconds.

    ``speed``: wave frequency (Hz); grab pace (1 = nominal, phases take 1/speed
    as long); stand: how fast the hand wanders (Hz). ``amplitude``: wave swing
    (mm, each side); grab grip strength (1: the index just reaches 255);
    stand: wander (mm). ``target_mm``: where the grabbed object stands on the
    table (table frame x, y). ``hand_scale``: the person's hand size (keep it
    the same across a schedule, or the fingertips jump between segments).
    """

    gesture: Gesture
    start_s: float
    duration_s: float
    speed: float = 1.0
    amplitude: float = 1.0
    target_mm: tuple[float, float] = (0.0, 0.0)
    hand_scale: float = 1.0

    def __post_init__(self) -> None:
        if self.gesture not in GESTURES:
            raise ValueError(f"gesture must be one of {GESTURES}, got {self.gesture!r}")
        if not (math.isfinite(self.start_s) and self.start_s >= 0):
            raise ValueError(f"start_s must be >= 0, got {self.start_s}")
        for name in ("duration_s", "speed", "hand_scale"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be positive, got {v}")
        if not (math.isfinite(self.amplitude) and self.amplitude >= 0):
            raise ValueError(f"amplitude must be >= 0, got {self.amplitude}")
        if not all(map(math.isfinite, self.target_mm)) or len(self.target_mm) != 2:
            raise ValueError(f"target_mm must be finite (x, y), got {self.target_mm}")

    @property
    def end_s(self) -> float:
        return self.start_s + self.duration_s


@dataclass(frozen=True, slots=True)
class _Pose:
    palm: Array  # table frame, mm
    rot: Array  # hand orientation
    closure: float  # 0 open .. 1 closed
    contact: float  # 0 .. 1: how hard the fingertips press (grab only)


def _grab_times(seg: Segment) -> tuple[float, float, float, float, float]:
    """Durations of reach, close, hold, release, return."""
    reach, close, release, back = (p / seg.speed for p in _GRAB_PHASES_S)
    motion = reach + close + release + back
    if motion > 0.9 * seg.duration_s:  # a short grab is a quick grab, with a short hold
        k = 0.9 * seg.duration_s / motion
        reach, close, release, back = reach * k, close * k, release * k, back * k
        motion *= k
    return reach, close, seg.duration_s - motion, release, back


def _minjerk_array(u: Array) -> Array:
    u = np.clip(u, 0.0, 1.0)
    out: Array = u * u * u * (10 - 15 * u + 6 * u * u)
    return out


def _grab_closures(seg: Segment, u: Array) -> Array:
    """How closed the hand is ``u`` seconds into a grab (0 open .. 1 closed), vectorised."""
    reach, close, hold, release, _back = _grab_times(seg)
    v = u - reach
    closing = _minjerk_array(v / close)
    opening = 1.0 - _minjerk_array((v - close - hold) / release)
    out: Array = np.select(
        [v < 0, v < close, v < close + hold, v < close + hold + release],
        [0.0, closing, 1.0, opening],
        0.0,
    )
    return out


def _grab_closure(seg: Segment, u: float) -> float:
    return float(_grab_closures(seg, np.array([u]))[0])


def _contact(closure: Array) -> Array:
    """How hard the fingertips press: only once they touch the object."""
    return _minjerk_array((closure - 0.35) / 0.65)


def _pose(seg: Segment, u: float) -> _Pose:
    """The hand ``u`` seconds into ``seg`` (without the person's global drift)."""
    eye = np.eye(3)
    if seg.gesture == "stand":
        # A wander that starts and ends at home, so segments join smoothly.
        env = math.sin(math.pi * min(1.0, u / seg.duration_s)) ** 2
        w = 2 * math.pi * seg.speed * u
        wander = seg.amplitude * env * np.array([math.sin(w), math.sin(0.7 * w + 1.0), 0.0])
        return _Pose(HOME_MM + wander, eye, 0.0, 0.0)
    if seg.gesture == "wave":
        ramp = min(_WAVE_RAMP_S, seg.duration_s / 4)
        env = min(_minjerk(u / ramp), _minjerk((seg.duration_s - u) / ramp))
        phase = math.sin(2 * math.pi * seg.speed * u)
        palm = HOME_MM + env * _WAVE_LIFT_MM + np.array([seg.amplitude * env * phase, 0.0, 0.0])
        # Fingers turn up as the hand rises, and the hand sways with the swing.
        rot = _rot_y(math.radians(20) * env * phase) @ _rot_x(math.pi / 2 * env)
        return _Pose(palm, rot, 0.0, 0.0)
    reach, close, hold, release, back = _grab_times(seg)
    tx, ty = seg.target_mm
    target = np.array([tx, ty, 0.0]) + _GRASP_PALM_OFFSET * np.array([1.0, seg.hand_scale, 1.0])
    down = np.array([0.0, 0.0, -15.0])
    arc = np.array([0.0, 0.0, 80.0])
    if u < reach:
        s = _minjerk(u / reach)
        return _Pose(HOME_MM + (target - HOME_MM) * s + arc * math.sin(math.pi * s), eye, 0.0, 0.0)
    u -= reach
    if u < close + hold + release:
        c = _grab_closure(seg, u + reach)
        return _Pose(target + down * c, eye, c, float(_contact(np.array(c))))
    s = _minjerk((u - close - hold - release) / back)
    return _Pose(target + (HOME_MM - target) * s + arc * math.sin(math.pi * s), eye, 0.0, 0.0)


@dataclass(frozen=True, slots=True)
class _Person:
    """What stays the same for one person: drift, tremor, glove gains and offsets."""

    drift: Array  # (3 axes, 3 terms, [amplitude mm, Hz, phase])
    tremor: Array  # (5 fingers, 3 axes, [amplitude mm, Hz, phase])
    gains: tuple[float, ...]
    base: tuple[float, ...]

    @classmethod
    def draw(cls, seed: int) -> _Person:
        rng = np.random.default_rng([abs(seed), 0 if seed >= 0 else 1, 7])
        drift = np.stack(
            [
                rng.uniform(1.0, 3.0, (3, 3)),
                rng.uniform(0.05, 0.3, (3, 3)),
                rng.uniform(0, 2 * math.pi, (3, 3)),
            ],
            axis=-1,
        )
        tremor = np.stack(
            [
                rng.uniform(0.3, 1.0, (5, 3)),
                rng.uniform(0.5, 1.5, (5, 3)),
                rng.uniform(0, 2 * math.pi, (5, 3)),
            ],
            axis=-1,
        )
        strength = float(rng.uniform(0.85, 1.15))
        gains = tuple(float(g * strength * rng.uniform(0.9, 1.1)) for g in _GRIP_GAINS)
        base = tuple(float(b) for b in rng.uniform(3.0, 15.0, N_FINGERS))
        return cls(drift, tremor, gains, base)

    def drift_at(self, t: float) -> Array:
        a, f, ph = self.drift[..., 0], self.drift[..., 1], self.drift[..., 2]
        d: Array = (a * np.sin(2 * math.pi * f * t + ph)).sum(axis=1)
        return d

    def tremor_at(self, t: float) -> Array:
        a, f, ph = self.tremor[..., 0], self.tremor[..., 1], self.tremor[..., 2]
        out: Array = a * np.sin(2 * math.pi * f * t + ph)
        return out


@dataclass(frozen=True, slots=True)
class GestureSchedule:
    """Back-to-back gesture segments from t = 0 (module docstring).

    ``seed`` draws the person's drift, finger tremor and glove gains, and the
    glove script's noise.
    """

    segments: tuple[Segment, ...]
    seed: int = 0
    _starts: tuple[float, ...] = field(init=False, repr=False, compare=False)
    _person: _Person = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.segments:
            raise ValueError("a schedule needs at least one segment")
        if self.segments[0].start_s != 0:
            raise ValueError(f"the first segment must start at 0, not {self.segments[0].start_s}")
        for a, b in zip(self.segments, self.segments[1:], strict=False):
            if not math.isclose(a.end_s, b.start_s, abs_tol=1e-9):
                raise ValueError(
                    f"segments must be back to back: one ends at {a.end_s:g} s,"
                    f" the next starts at {b.start_s:g} s"
                )
        object.__setattr__(self, "_starts", tuple(s.start_s for s in self.segments))
        object.__setattr__(self, "_person", _Person.draw(self.seed))

    @classmethod
    def generate(
        cls,
        seed: int,
        duration_s: float,
        *,
        gestures: Sequence[Gesture] = ("wave", "grab"),
        stand_s: tuple[float, float] = (1.0, 3.0),
    ) -> GestureSchedule:
        """Stand, a gesture, stand, a gesture, ... for ``duration_s``; one person per seed.

        Gestures are drawn from ``gestures``: waves of 2-4 s at 1-3 Hz, 60-150 mm
        each side (less for fast waves: the palm stays under 1.2 m/s); grabs
        of 2.5-4 s at 0.8-1.25 x the nominal pace, grip 0.6-1.4, objects
        anywhere within reach on the table. Stands last ``stand_s`` (min, max)
        seconds. The last segment is cut to end at ``duration_s`` (as a stand).
        """
        if not (math.isfinite(duration_s) and duration_s > 0):
            raise ValueError(f"duration_s must be positive, got {duration_s}")
        if not gestures or any(g not in GESTURES for g in gestures):
            raise ValueError(f"gestures must be a non-empty subset of {GESTURES}")
        rng = random.Random(f"{seed}/schedule")
        scale = rng.uniform(0.85, 1.15)
        segments: list[Segment] = []
        t = 0.0
        while t < duration_s:
            stand = Segment(
                "stand",
                t,
                rng.uniform(*stand_s),
                speed=rng.uniform(0.2, 0.6),
                amplitude=rng.uniform(2.0, 8.0),
                hand_scale=scale,
            )
            segments.append(stand)
            t = stand.end_s
            g = rng.choice(list(gestures))
            if g == "wave":
                hz = rng.uniform(1.0, 3.0)
                # Fast waves are small ones: the palm stays under ~1.2 m/s.
                swing = min(rng.uniform(60.0, 150.0), _WAVE_MAX_SPEED_MM_S / (2 * math.pi * hz))
                seg = Segment(
                    "wave", t, rng.uniform(2.0, 4.0), speed=hz, amplitude=swing, hand_scale=scale
                )
            elif g == "grab":
                seg = Segment(
                    "grab",
                    t,
                    rng.uniform(2.5, 4.0),
                    speed=rng.uniform(0.8, 1.25),
                    amplitude=rng.uniform(0.6, 1.4),
                    target_mm=(rng.uniform(-350.0, 350.0), rng.uniform(-100.0, 250.0)),
                    hand_scale=scale,
                )
            else:
                seg = Segment(
                    "stand",
                    t,
                    rng.uniform(*stand_s),
                    speed=rng.uniform(0.2, 0.6),
                    amplitude=rng.uniform(2.0, 8.0),
                    hand_scale=scale,
                )
            segments.append(seg)
            t = seg.end_s
        # Cut at duration_s: drop what starts after it; the last one becomes a
        # stand (a gesture squeezed into what is left would be a sprint).
        kept = [s for s in segments if s.start_s < duration_s]
        last = kept[-1]
        if last.end_s > duration_s:
            kept[-1] = Segment(
                "stand",
                last.start_s,
                duration_s - last.start_s,
                speed=0.3,
                amplitude=3.0,
                hand_scale=scale,
            )
        return cls(tuple(kept), seed)

    @property
    def duration_s(self) -> float:
        return self.segments[-1].end_s

    def segment_at(self, t: float) -> Segment | None:
        """The segment in force at ``t`` (``None`` outside 0 .. duration)."""
        if not 0 <= t < self.duration_s:
            return None
        return self.segments[bisect.bisect_right(self._starts, t) - 1]

    def label_at(self, t: float) -> str:
        """The gesture at ``t``: ground truth for training; ``"stand"`` outside the schedule."""
        seg = self.segment_at(t)
        return "stand" if seg is None else seg.gesture

    def _pose_at(self, t: float) -> tuple[_Pose, float]:
        seg = self.segment_at(t)
        if seg is None:  # before or after: resting at home
            last = self.segments[-1]
            return _Pose(HOME_MM, np.eye(3), 0.0, 0.0), last.hand_scale
        return _pose(seg, t - seg.start_s), seg.hand_scale

    def fingertips_table(self, t: float) -> Array:
        """Noise-free fingertip positions (5, 3) in the table frame at ``t`` (mm)."""
        pose, scale = self._pose_at(t)
        person = self._person
        tips = _TIPS * scale
        grasp = _GRASP_POINT * scale
        tips = tips + (grasp - tips) * (_CLOSE_SHARE * pose.closure)
        out: Array = pose.palm + person.drift_at(t) + tips @ pose.rot.T + person.tremor_at(t)
        return out

    def pressures_at(self, t: float) -> tuple[float, ...]:
        """Noise-free glove readings (unclamped) at ``t``."""
        return tuple(float(v) for v in self._pressures(np.array([t]))[0])

    def _pressures(self, t: Array) -> Array:
        """Noise-free readings (len(t), 5) at the sorted times ``t``."""
        person = self._person
        out = np.tile(np.asarray(person.base), (len(t), 1))
        gains = np.asarray(person.gains)
        for seg in self.segments:
            if seg.gesture != "grab":
                continue
            lo, hi = np.searchsorted(t, [seg.start_s, seg.end_s], side="left")
            if lo == hi:
                continue
            closure = _grab_closures(seg, t[lo:hi] - seg.start_s)
            press = _FULL_SCALE * seg.amplitude * _contact(closure)
            out[lo:hi] += press[:, None] * gains
        return out

    def glove_script(self, period_s: float = NOMINAL_PERIOD_S) -> list[Pressures]:
        """The glove's messages over the schedule, one per ``period_s`` (0..255, ±2 noise)."""
        if not (math.isfinite(period_s) and period_s > 0):
            raise ValueError(f"period_s must be positive, got {period_s}")
        n = math.ceil(self.duration_s / period_s)
        clean = self._pressures(np.arange(n, dtype=np.float64) * period_s)
        rng = np.random.default_rng([abs(self.seed), int(self.seed < 0), 11])
        noisy = np.clip(np.rint(clean) + rng.integers(-2, 3, clean.shape), 0, 255).astype(int)
        return [(a, b, c, d, e) for a, b, c, d, e in noisy.tolist()]


class SimHand:
    """The schedule's hand in the mocap world, with noise and occlusions (module docstring).

    ``table`` is the true table frame (world -> table); the table markers sit
    on its corners (``TABLE_CORNERS_MM``). With ``loop`` the motion repeats
    after the schedule's end; otherwise the hand rests at home. Noise and
    occlusions never repeat.
    """

    def __init__(
        self,
        schedule: GestureSchedule,
        seed: int = 0,
        *,
        noise_mm: float = 0.5,
        occlusion_rate_hz: float = 0.5,
        occlusion_s: tuple[float, float] = (0.02, 0.3),
        table: TableFrame = SIM_TABLE,
        loop: bool = True,
    ) -> None:
        if not (math.isfinite(noise_mm) and noise_mm >= 0):
            raise ValueError(f"noise_mm must be >= 0, got {noise_mm}")
        if not (math.isfinite(occlusion_rate_hz) and occlusion_rate_hz >= 0):
            raise ValueError(f"occlusion_rate_hz must be >= 0, got {occlusion_rate_hz}")
        lo, hi = occlusion_s
        if not 0 < lo <= hi:
            raise ValueError(f"occlusion_s must be (min, max) with 0 < min <= max, got {lo, hi}")
        self.schedule = schedule
        self.seed = seed
        self.noise_mm = noise_mm
        self.occlusion_rate_hz = occlusion_rate_hz
        self.occlusion_s = (lo, hi)
        self.table = table
        self.loop = loop
        self._markers_world = table.to_world(TABLE_CORNERS_MM)
        # Occlusions per marker, drawn lazily in time order from a stream of their own.
        self._occ_rng = [random.Random(f"{seed}/occlusion/{k}") for k in range(N_FINGERS)]
        self._occ_start: list[list[float]] = [[] for _ in range(N_FINGERS)]
        self._occ_end: list[list[float]] = [[] for _ in range(N_FINGERS)]
        self._occ_drawn = [0.0] * N_FINGERS

    @classmethod
    def from_config(
        cls, config: SimMocapConfig, schedule: GestureSchedule | None = None
    ) -> SimHand:
        if schedule is None:
            schedule = GestureSchedule.generate(config.seed, 600.0)
        return cls(
            schedule,
            config.seed,
            noise_mm=config.noise_mm,
            occlusion_rate_hz=config.occlusion_rate_hz,
            occlusion_s=config.occlusion_s,
        )

    def _motion_time(self, t: float) -> float:
        return t % self.schedule.duration_s if self.loop else t

    def truth_table(self, t: float) -> Array:
        """Noise-free fingertips (5, 3) at ``t``, table frame, mm."""
        return self.schedule.fingertips_table(self._motion_time(t))

    def truth(self, t: float) -> Array:
        """Noise-free fingertips (5, 3) at ``t``, world frame, mm."""
        return self.table.to_world(self.truth_table(t))

    def table_markers(self) -> Array:
        """The noise-free table markers table1..table4 (4, 3), world frame."""
        return self._markers_world.copy()

    def _draw_until(self, k: int, t: float) -> None:
        rng, lo_hi = self._occ_rng[k], self.occlusion_s
        while self._occ_drawn[k] <= t:
            if self.occlusion_rate_hz == 0:
                self._occ_drawn[k] = math.inf
                return
            start = self._occ_drawn[k] + rng.expovariate(self.occlusion_rate_hz)
            end = start + rng.uniform(*lo_hi)
            self._occ_start[k].append(start)
            self._occ_end[k].append(end)
            self._occ_drawn[k] = end

    def occlusions(self, k: int, until_s: float) -> list[tuple[float, float]]:
        """Marker ``k``'s occlusions [start, end) that start before ``until_s``."""
        self._draw_until(k, until_s)
        return [
            (s, e) for s, e in zip(self._occ_start[k], self._occ_end[k], strict=True) if s < until_s
        ]

    def visible(self, t: float) -> tuple[bool, ...]:
        out = []
        for k in range(N_FINGERS):
            self._draw_until(k, t)
            i = bisect.bisect_right(self._occ_start[k], t) - 1
            out.append(not (i >= 0 and t < self._occ_end[k][i]))
        return tuple(out)

    def observation(self, t: float, frame: int, t_ns: int | None = None) -> MarkerObservation:
        """What the mocap system reports for frame ``frame`` at sim time ``t`` (s).

        Noise is a function of (seed, frame); occluded markers read (0, 0, 0),
        as Vicon reports them. ``t_ns`` defaults to ``t`` in ns.
        """
        rng = np.random.default_rng([abs(self.seed), int(self.seed < 0), frame])
        noise = rng.normal(0.0, self.noise_mm, (N_FINGERS + 4, 3))
        world = self.truth(t) + noise[:N_FINGERS]
        visible = self.visible(t)
        world[~np.asarray(visible)] = 0.0
        table = self._markers_world + noise[N_FINGERS:]
        stamp = round(t * 1e9) if t_ns is None else t_ns
        return MarkerObservation(stamp, frame & 0xFFFFFFFF, world, visible, table)


class SimMocapSource(MocapSource):
    """``SimHand`` observations at ``config.rate_hz`` on the event loop.

    Frame ``k`` (numbered from 1) is due at ``start + k / rate_hz`` on the
    loop's clock (absolute deadlines: a late wake-up does not delay the next
    frame). A wake-up later than a period skips the frames it missed, as a
    mocap client that falls behind does (counted as ``dropped``).
    ``t_ns`` is the host monotonic clock when the frame is made.
    """

    name = "sim"

    def __init__(
        self,
        config: SimMocapConfig,
        *,
        schedule: GestureSchedule | None = None,
        table: TableFrame | None = None,
        occlusion: OcclusionConfig | None = None,
        on_sample: SampleCallback | None = None,
        on_observation: ObservationCallback | None = None,
        hand: SimHand | None = None,
    ) -> None:
        super().__init__(
            table=table, occlusion=occlusion, on_sample=on_sample, on_observation=on_observation
        )
        self.config = config
        self.hand = hand if hand is not None else SimHand.from_config(config, schedule)

    async def _stream(self) -> None:
        loop = asyncio.get_running_loop()
        period = 1.0 / self.config.rate_hz
        start = loop.time()
        self._connected()
        k = 0
        while not self._stopping.is_set():
            delay = start + k * period - loop.time()
            if delay > 0:
                await asyncio.sleep(delay)
                if self._stopping.is_set():
                    return
            # Frames whose time passed while the loop was busy are skipped, not burst out.
            k = max(k, int((loop.time() - start) / period))
            t_ns = time.monotonic_ns()
            self._observe(self.hand.observation(k * period, k + 1, t_ns))
            k += 1
