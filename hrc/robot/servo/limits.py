"""xArm 6 motion limits and the per-tick safety limiter.

The limiter is a safety net, not a controller: a feasible trajectory passes
through unchanged; anything else (NaN, jumps, out-of-range poses) is clamped so
that every command stays inside the position, velocity and acceleration limits,
and every clamp is counted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntFlag

import numpy as np
import numpy.typing as npt

from hrc.errors import ConfigError

FloatArray = npt.NDArray[np.float64]

TAU = 2.0 * math.pi
# UFactory xArm 6 joint ranges (user manual), rad.
XARM6_LOWER: tuple[float, ...] = (-TAU, -2.059, -3.927, -TAU, -1.69297, -TAU)
XARM6_UPPER: tuple[float, ...] = (TAU, 2.0944, 0.19198, TAU, math.pi, TAU)
N_JOINTS = 6
_FLAG_TOL = 1e-12


@dataclass(frozen=True)
class JointLimits:
    """Position (rad), speed (rad/s), acceleration (rad/s²) and gripper limits."""

    lower: tuple[float, ...] = XARM6_LOWER
    upper: tuple[float, ...] = XARM6_UPPER
    # Joint speeds over 180 deg/s can fail on the controller (FIELD-NOTES section 4).
    max_speed: float = math.radians(180.0)
    max_accel: float = 20.0
    gripper_min: float = 0.0
    gripper_max: float = 850.0

    def __post_init__(self) -> None:
        if len(self.lower) != N_JOINTS or len(self.upper) != N_JOINTS:
            raise ConfigError(f"joint limits need {N_JOINTS} values each")
        if any(not lo < hi for lo, hi in zip(self.lower, self.upper, strict=True)):
            raise ConfigError("every lower joint limit must be below its upper limit")
        if not (self.max_speed > 0 and self.max_accel > 0):
            raise ConfigError("max_speed and max_accel must be positive")
        if not self.gripper_min < self.gripper_max:
            raise ConfigError("gripper_min must be below gripper_max")

    def lower_array(self) -> FloatArray:
        return np.asarray(self.lower, dtype=np.float64)

    def upper_array(self) -> FloatArray:
        return np.asarray(self.upper, dtype=np.float64)


class Clamp(IntFlag):
    """What the limiter changed on one tick."""

    NONE = 0
    NON_FINITE = 1
    POSITION = 2
    VELOCITY = 4
    ACCELERATION = 8
    GRIPPER = 16


@dataclass
class ClampCounts:
    """Ticks on which each clamp acted."""

    non_finite: int = 0
    position: int = 0
    velocity: int = 0
    acceleration: int = 0
    gripper: int = 0

    def add(self, flags: Clamp) -> None:
        self.non_finite += bool(flags & Clamp.NON_FINITE)
        self.position += bool(flags & Clamp.POSITION)
        self.velocity += bool(flags & Clamp.VELOCITY)
        self.acceleration += bool(flags & Clamp.ACCELERATION)
        self.gripper += bool(flags & Clamp.GRIPPER)


def _stop_step(distance: FloatArray, a_tick: float) -> FloatArray:
    """Largest step s >= 0 after which braking by ``a_tick`` per tick still stops
    within ``distance``: s + D(s) <= d, D(s) = sum of (s - i*a) for i = 1..floor(s/a).

    s + D(s) is piecewise linear (slope k + 1 on [k*a, (k+1)*a)), so it inverts exactly.
    """
    d = np.maximum(distance, 0.0)
    k = np.floor((np.sqrt(1.0 + 8.0 * d / a_tick) - 1.0) / 2.0)
    return d / (k + 1.0) + a_tick * k / 2.0


@dataclass
class SafetyLimiter:
    """Per-tick clamp of joint commands; starts at rest at ``initial_q``."""

    limits: JointLimits
    dt: float
    initial_q: FloatArray
    initial_gripper: float = 0.0
    counts: ClampCounts = field(default_factory=ClampCounts)
    last_flags: Clamp = Clamp.NONE

    def __post_init__(self) -> None:
        self._lo = self.limits.lower_array()
        self._hi = self.limits.upper_array()
        self._v_tick = self.limits.max_speed * self.dt
        self._a_tick = self.limits.max_accel * self.dt * self.dt
        self.reset(self.initial_q, self.initial_gripper)

    def reset(self, q: FloatArray, gripper: float = 0.0) -> None:
        """Start again at rest at ``q`` (clamped into the limits)."""
        q = np.asarray(q, dtype=np.float64)[:N_JOINTS]
        if not np.all(np.isfinite(q)):
            raise ConfigError("the limiter cannot start from a non-finite pose")
        self._q = np.clip(q, self._lo, self._hi)
        self._step = np.zeros(N_JOINTS)
        g = gripper if math.isfinite(gripper) else self.limits.gripper_min
        self._g = min(max(g, self.limits.gripper_min), self.limits.gripper_max)

    @property
    def q(self) -> FloatArray:
        return self._q.copy()

    @property
    def at_rest(self) -> bool:
        return bool(np.all(self._step == 0.0))

    def apply(self, target: FloatArray | None) -> FloatArray:
        """The safe command for this tick; None (or a non-finite target) holds.

        Holding means steering to the last safe pose under the same
        acceleration limit, so a rejected target decelerates instead of jerking.
        """
        flags = Clamp.NONE
        if target is None:
            want = self._q
        else:
            t = np.asarray(target, dtype=np.float64)[:N_JOINTS]
            if t.shape != (N_JOINTS,) or not np.all(np.isfinite(t)):
                flags |= Clamp.NON_FINITE
                want = self._q
            else:
                want = np.clip(t, self._lo, self._hi)
                if not np.array_equal(want, t):
                    flags |= Clamp.POSITION
        desired = want - self._q
        # Intersect the acceleration, speed and stop-before-the-limit windows.
        lo_a = self._step - self._a_tick
        hi_a = self._step + self._a_tick
        brake_lo = -_stop_step(self._q - self._lo, self._a_tick)
        brake_hi = _stop_step(self._hi - self._q, self._a_tick)
        lo = np.maximum(np.maximum(lo_a, -self._v_tick), brake_lo)
        hi = np.minimum(np.minimum(hi_a, self._v_tick), brake_hi)
        step = np.minimum(np.maximum(desired, lo), hi)
        # Rounding-level differences are not clamps worth counting.
        if np.any(np.abs(step - desired) > _FLAG_TOL):
            if np.any(np.abs(desired) > self._v_tick):
                flags |= Clamp.VELOCITY
            if np.any((desired < lo_a) | (desired > hi_a)):
                flags |= Clamp.ACCELERATION
            if not flags & (Clamp.VELOCITY | Clamp.ACCELERATION):
                flags |= Clamp.POSITION
        q = np.clip(self._q + step, self._lo, self._hi)
        self._step = q - self._q
        self._q = q
        self.last_flags = flags
        self.counts.add(flags)
        return q.copy()

    def gripper(self, target: float) -> float:
        """Clamp a gripper target into range; a non-finite one holds the last."""
        if not math.isfinite(target):
            self.counts.add(Clamp.NON_FINITE)
            return self._g
        g = min(max(target, self.limits.gripper_min), self.limits.gripper_max)
        if g != target:
            self.counts.add(Clamp.GRIPPER)
        self._g = g
        return g


def smooth_move(
    from_q: FloatArray, to_q: FloatArray, limits: JointLimits, dt: float, margin: float = 0.9
) -> FloatArray:
    """Synchronised trapezoidal move from rest to rest, sampled every ``dt``.

    Returns the (M, 6) commands after ``from_q``, ending exactly at ``to_q``
    (clamped into the limits); empty when there is nothing to do. The slowest
    joint sets the duration at ``margin`` of the speed and acceleration limits;
    the others follow the same normalised profile, scaled down.
    """
    lo, hi = limits.lower_array(), limits.upper_array()
    a = np.clip(np.asarray(from_q, dtype=np.float64)[:N_JOINTS], lo, hi)
    b = np.clip(np.asarray(to_q, dtype=np.float64)[:N_JOINTS], lo, hi)
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise ConfigError("smooth_move needs finite poses")
    delta = b - a
    dist = float(np.max(np.abs(delta)))
    if dist == 0.0:
        return np.empty((0, N_JOINTS))
    v = limits.max_speed * margin
    acc = limits.max_accel * margin
    if dist >= v * v / acc:
        t_acc = v / acc
        total = dist / v + t_acc
    else:
        t_acc = math.sqrt(dist / acc)
        total = 2.0 * t_acc
        v = acc * t_acc
    n = max(1, math.ceil(total / dt))
    # Stretch time to a whole number of ticks: slower, so still within limits.
    t = np.arange(1, n + 1) * dt * (total / (n * dt))
    s = np.where(
        t < t_acc,
        0.5 * acc * t * t,
        np.where(
            t <= total - t_acc,
            0.5 * acc * t_acc * t_acc + v * (t - t_acc),
            dist - 0.5 * acc * (total - t) ** 2,
        ),
    )
    frac = np.clip(s / dist, 0.0, 1.0)
    path = a + frac[:, None] * delta[None, :]
    path[-1] = b
    return path


def check_limits(q: FloatArray, dt: float, limits: JointLimits, share: float = 1.0) -> None:
    """Raise ConfigError if ``q`` (M, 7) leaves the position/speed limits (x ``share``)."""
    j = q[:, :6]
    if np.any(j < limits.lower_array()) or np.any(j > limits.upper_array()):
        raise ConfigError("a joint leaves its position range")
    if len(q) > 1:
        speed = float(np.max(np.abs(np.diff(j, axis=0)))) / dt
        if speed > limits.max_speed * share:
            raise ConfigError(f"joint speed {speed:.3f} rad/s over the limit")
    g = q[:, 6]
    if np.any(g < limits.gripper_min) or np.any(g > limits.gripper_max):
        raise ConfigError("gripper outside its range")
