"""Where things move in a demonstration: the arm's motion span and a suggested label span.

``motion_span`` finds the robot's response in robot.csv: the first and last
samples that leave the rest pose of the start and of the end (joints by
``joint_tol`` rad, gripper by ``gripper_tol`` units), each walked back to where
the motion really begins (deviation under a hundredth of the tolerance), so a
ProMP fitted on it starts and ends at rest.

``suggest_span`` proposes the gesture's rows for the labeller: the hand's
excursion from its resting position (the median fingertip deviation, markers
that are LOST left out) that begins within ``window_s`` before the arm moved
(the person gestured, the robot reacted). Without such an excursion it falls
back to the robot's span shifted by a typical reaction time.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

import numpy as np
import numpy.typing as npt

from hrc.demos.format import COL_FLAGS, Demonstration
from hrc.errors import ConfigError
from hrc.wire import FrameFlags, MarkerState

FloatArray = npt.NDArray[np.float64]

REST_S: Final = 0.25
# Hand excursion threshold (mm from rest) and the speed under which the hand is still.
HAND_HIGH_MM: Final = 50.0
HAND_STILL_MM_S: Final = 50.0
# Half-width (rows) of the centred difference for hand speed: ~100 ms, noise averages out.
_SPEED_HALF: Final = 4


@dataclass(frozen=True, slots=True)
class MotionSpan:
    """Rows ``start..end`` (inclusive) of robot.csv, and their times (robot clock, s)."""

    start: int
    end: int
    t_start_s: float
    t_end_s: float


@dataclass(frozen=True, slots=True)
class Suggestion:
    """Human rows ``start..end`` (inclusive); ``method``: "hand" or "reaction"."""

    start: int
    end: int
    method: str
    robot: MotionSpan


def _deviation(q: FloatArray, rest: FloatArray, joint_tol: float, gripper_tol: float) -> FloatArray:
    joints = np.max(np.abs(q[:, :6] - rest[:6]), axis=1) / joint_tol
    grip = np.abs(q[:, 6] - rest[6]) / gripper_tol
    out: FloatArray = np.maximum(joints, grip)
    return out


def motion_span(
    t: FloatArray,
    q: FloatArray,
    *,
    joint_tol: float = 0.01,
    gripper_tol: float = 5.0,
) -> MotionSpan | None:
    """The arm's response in (M,) times and (M, 7) states, or None when it never moved."""
    if len(t) < 3:
        return None
    n_rest = max(1, int(np.searchsorted(t, t[0] + REST_S)))
    rest0 = np.median(q[:n_rest], axis=0)
    m_rest = max(1, len(t) - int(np.searchsorted(t, t[-1] - REST_S)))
    rest1 = np.median(q[-m_rest:], axis=0)
    d0 = _deviation(q, rest0, joint_tol, gripper_tol)
    d1 = _deviation(q, rest1, joint_tol, gripper_tol)
    moving0 = np.flatnonzero(d0 > 1.0)
    moving1 = np.flatnonzero(d1 > 1.0)
    if len(moving0) == 0 or len(moving1) == 0:
        return None
    first, last = int(moving0[0]), int(moving1[-1])
    calm0 = np.flatnonzero(d0[:first] <= 0.01)
    start = int(calm0[-1]) if len(calm0) else 0
    calm1 = np.flatnonzero(d1[last + 1 :] <= 0.01)
    end = last + 1 + int(calm1[0]) if len(calm1) else len(t) - 1
    if end <= start:
        return None
    return MotionSpan(start, end, float(t[start]), float(t[end]))


def hand_deviation_mm(
    demo: Demonstration, rest_s: float = 0.5, *, at_end: bool = False
) -> FloatArray:
    """(T,) median over fingertips of the distance from each one's resting position.

    Rest is the median of the first (``at_end``: last) ``rest_s`` of rows; LOST
    markers and rows without mocap are left out (NaN when no marker is usable).
    """
    pos = demo.positions_mm  # (T, 5, 3)
    t = demo.human_t_s
    usable = _usable(demo)
    if at_end:
        rest_rows = slice(int(np.searchsorted(t, t[-1] - rest_s)), len(t))
    else:
        rest_rows = slice(0, max(1, int(np.searchsorted(t, t[0] + rest_s))))
    rest = np.full((pos.shape[1], 3), np.nan)
    for k in range(pos.shape[1]):
        rows = usable[rest_rows, k]
        if rows.any():
            rest[k] = np.median(pos[rest_rows][rows, k], axis=0)
    dist = np.linalg.norm(pos - rest[None], axis=2)
    dist[~usable] = np.nan
    out = np.full(len(dist), np.nan)
    ok = ~np.all(np.isnan(dist), axis=1)
    out[ok] = np.nanmedian(dist[ok], axis=1)
    return out


def _usable(demo: Demonstration) -> npt.NDArray[np.bool_]:
    usable = demo.marker_states != MarkerState.LOST
    no_mocap = demo.human[:, COL_FLAGS].astype(np.int64) & FrameFlags.MOCAP_NONE != 0
    out: npt.NDArray[np.bool_] = usable & ~no_mocap[:, None]
    return out


def hand_speed_mm_s(demo: Demonstration) -> FloatArray:
    """(T,) median over usable fingertips of their speed (centred difference, ~100 ms)."""
    pos = demo.positions_mm
    t = demo.human_t_s
    n, h = len(t), _SPEED_HALF
    out = np.full(n, np.nan)
    if n <= 2 * h:
        return out
    usable = _usable(demo)
    both = usable[2 * h :] & usable[: -2 * h]
    disp = np.linalg.norm(pos[2 * h :] - pos[: -2 * h], axis=2)
    speed = disp / (t[2 * h :] - t[: -2 * h])[:, None]
    speed[~both] = np.nan
    ok = ~np.all(np.isnan(speed), axis=1)
    mid = np.full(len(speed), np.nan)
    mid[ok] = np.nanmedian(speed[ok], axis=1)
    out[h:-h] = mid
    return out


def suggest_span(
    demo: Demonstration,
    *,
    window_s: float = 2.0,
    reaction_s: float = 0.5,
) -> Suggestion:
    """The gesture's rows, from the arm's motion onset (module docstring)."""
    robot = motion_span(demo.robot_t_s, demo.robot_q)
    if robot is None:
        raise ConfigError(
            "the arm never moves in this demonstration: nothing to anchor on",
            source=str(demo.path or ""),
        )
    t = demo.human_t_s
    dev0 = np.nan_to_num(hand_deviation_mm(demo), nan=np.inf)
    dev1 = np.nan_to_num(hand_deviation_mm(demo, at_end=True), nan=np.inf)
    lo = int(np.searchsorted(t, robot.t_start_s - window_s))
    hi = int(np.searchsorted(t, robot.t_start_s + 1.0))
    cross = np.flatnonzero(np.isfinite(dev0[lo:hi]) & (dev0[lo:hi] > HAND_HIGH_MM))
    if len(cross):
        first = lo + int(cross[0])
        # Walk out from the clear excursion to where the hand was still.
        still = np.nan_to_num(hand_speed_mm_s(demo), nan=np.inf) < HAND_STILL_MM_S
        calm = np.flatnonzero(still[:first])
        start = int(calm[-1]) + 1 if len(calm) else 0
        away = np.flatnonzero(np.isfinite(dev1) & (dev1 > HAND_HIGH_MM))
        last = max(first, int(away[-1])) if len(away) else first
        back = np.flatnonzero(still[last:])
        end = last + int(back[0]) - 1 if len(back) else len(t) - 1
        return Suggestion(start, max(start, end), "hand", robot)
    start = int(np.searchsorted(t, robot.t_start_s - reaction_s))
    end = int(np.searchsorted(t, robot.t_end_s - reaction_s)) - 1
    start = min(max(start, 0), len(t) - 1)
    end = min(max(end, start), len(t) - 1)
    return Suggestion(start, end, "reaction", robot)
