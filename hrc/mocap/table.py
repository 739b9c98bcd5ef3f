"""The table frame: where fingertip coordinates are measured from.

Four markers sit on the table's corners, **table1 .. table4 in order around
the table** (each next to the one before; either direction). From one frame of
them ``TableFrame.from_markers`` builds:

* **origin** = the centroid of the four markers (the table centre);
* **z** = the table normal: the normal of the plane fitted to the four markers
  (least squares), its sign chosen so that z points along the world's up axis
  (``up``, Vicon's +Z by default);
* **x** = the mean of the two parallel edges table1->table2 and table4->table3,
  with its component along z removed (so x lies in the table plane);
* **y** = z x x: right-handed. Numbered counter-clockwise seen from above,
  table3 and table4 are on the +y side.

A point's table coordinates are ``R (p - origin)``, the rows of ``R`` being
the table axes in world coordinates. Moving or turning the table (or the mocap
calibration) moves its markers with it, so the table coordinates of a hand on
it do not change.

The thesis (Algorithm 5.2, Source Code 2) only subtracted an origin: x and y
from the midpoint of markers 1 and 4 (its text says x from 1-2 and y from 3-4),
z from the mean of all four, and no rotation at all, so turning the table
turned every coordinate. ``thesis_origin`` reproduces it for comparison.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Final

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]
Vec3 = tuple[float, float, float]

#: World up axis of a default Vicon calibration (Z up).
Z_UP: Final[Vec3] = (0.0, 0.0, 1.0)
#: Markers closer than this (mm) are taken as one marker counted twice.
MIN_MARKER_DISTANCE_MM: Final[float] = 10.0
# |sin| of the angle below which two directions count as parallel.
_SIN_PARALLEL: Final = 1e-3
# A table is level: a normal further than 60 deg from up means a wrong up axis.
_MIN_UP_COS: Final = 0.5
# Tolerance of the orthonormality check on loaded rotations (TOML keeps 17 digits).
_ORTHO_TOL: Final = 1e-6
_NAMES: Final = ("table1", "table2", "table3", "table4")


def _vec(p: npt.ArrayLike, name: str) -> Array:
    a = np.asarray(p, dtype=np.float64)
    if a.shape != (3,):
        raise ValueError(f"{name} must be an xyz point, got shape {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} is not finite: {a.tolist()}")
    return a


@dataclass(frozen=True, slots=True)
class TableFrame:
    """A rigid map from the mocap world frame to the table frame (module docstring).

    ``origin_mm`` is the table origin in world coordinates; ``rotation`` three
    rows, the table's x, y and z axes in world coordinates (orthonormal,
    right-handed; checked).
    """

    origin_mm: Vec3
    rotation: tuple[Vec3, Vec3, Vec3]
    _origin: Array = field(init=False, repr=False, compare=False)
    _rot: Array = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        origin = _vec(self.origin_mm, "origin_mm")
        rot = np.asarray(self.rotation, dtype=np.float64)
        if rot.shape != (3, 3) or not np.isfinite(rot).all():
            raise ValueError(f"rotation must be a finite 3x3 matrix, got {self.rotation!r}")
        if not np.allclose(rot @ rot.T, np.eye(3), rtol=0.0, atol=_ORTHO_TOL):
            raise ValueError("rotation is not orthonormal")
        if np.linalg.det(rot) < 0:
            raise ValueError("rotation is a reflection (left-handed axes)")
        origin.flags.writeable = False
        rot.flags.writeable = False
        object.__setattr__(self, "_origin", origin)
        object.__setattr__(self, "_rot", rot)
        # Plain floats, so equality and repr do not depend on how it was built.
        object.__setattr__(self, "origin_mm", tuple(float(v) for v in origin))
        object.__setattr__(self, "rotation", tuple(tuple(float(v) for v in row) for row in rot))

    @classmethod
    def identity(cls) -> TableFrame:
        """The world frame itself (table coordinates = world coordinates)."""
        return cls((0.0, 0.0, 0.0), ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)))

    @classmethod
    def from_arrays(cls, origin: npt.ArrayLike, rotation: npt.ArrayLike) -> TableFrame:
        o = np.asarray(origin, dtype=np.float64)
        r = np.asarray(rotation, dtype=np.float64)
        if o.shape != (3,) or r.shape != (3, 3):
            raise ValueError(f"need origin (3,) and rotation (3, 3), got {o.shape}, {r.shape}")
        return cls(
            (float(o[0]), float(o[1]), float(o[2])),
            (
                (float(r[0, 0]), float(r[0, 1]), float(r[0, 2])),
                (float(r[1, 0]), float(r[1, 1]), float(r[1, 2])),
                (float(r[2, 0]), float(r[2, 1]), float(r[2, 2])),
            ),
        )

    @classmethod
    def from_markers(
        cls,
        table1: npt.ArrayLike,
        table2: npt.ArrayLike,
        table3: npt.ArrayLike,
        table4: npt.ArrayLike,
        *,
        up: Sequence[float] = Z_UP,
    ) -> TableFrame:
        """The frame the four corner markers define (module docstring).

        Raises ``ValueError`` naming the problem for non-finite, coincident or
        collinear markers, markers not in order around the table, and a table
        tilted more than 60 deg from level (relative to ``up``: a wrong up axis).
        """
        p = [_vec(m, n) for m, n in zip((table1, table2, table3, table4), _NAMES, strict=True)]
        up_v = _vec(up, "up")
        if not np.linalg.norm(up_v) > 0:
            raise ValueError("up must not be the zero vector")
        for i in range(4):
            for j in range(i + 1, 4):
                if np.linalg.norm(p[i] - p[j]) < MIN_MARKER_DISTANCE_MM:
                    raise ValueError(
                        f"{_NAMES[i]} and {_NAMES[j]} coincide (closer than"
                        f" {MIN_MARKER_DISTANCE_MM:g} mm): one marker seen twice?"
                    )
        pts = np.stack(p)
        centred = pts - pts.mean(axis=0)
        _u, sv, vt = np.linalg.svd(centred)
        if sv[1] <= _SIN_PARALLEL * sv[0]:
            raise ValueError("table markers are collinear: they do not span a plane")
        z = vt[2]  # the best-fit plane's normal, whatever the marker order
        up_dot = float(z @ up_v) / float(np.linalg.norm(up_v))
        if abs(up_dot) < _MIN_UP_COS:
            raise ValueError(
                f"the table normal is {math.degrees(math.acos(abs(up_dot))):.0f} deg from the"
                " up axis: is up set for this mocap calibration?"
            )
        if up_dot < 0:
            z = -z
        # In order around the table, the outline 1-2-3-4 turns the same way at
        # every corner; out of order, it crosses itself and the turns disagree.
        turns = [
            float(np.cross(pts[(i + 1) % 4] - pts[i], pts[(i + 2) % 4] - pts[(i + 1) % 4]) @ z)
            for i in range(4)
        ]
        if not (all(t > 0 for t in turns) or all(t < 0 for t in turns)):
            raise ValueError(
                "table markers are not in order around the table: the outline"
                " table1-table2-table3-table4 crosses itself (or is not convex)"
            )
        x_raw = (pts[1] - pts[0] + pts[2] - pts[3]) / 2
        x_in_plane = x_raw - (x_raw @ z) * z
        if np.linalg.norm(x_in_plane) < _SIN_PARALLEL * sv[0]:
            raise ValueError("edges table1->table2 and table4->table3 cancel out: no x axis")
        x = x_in_plane / np.linalg.norm(x_in_plane)
        y = np.cross(z, x)
        origin = (p[0] + p[1] + p[2] + p[3]) / 4
        return cls.from_arrays(origin, np.stack([x, y, z]))

    @property
    def origin(self) -> Array:
        """The origin as a read-only (3,) array."""
        return self._origin

    @property
    def matrix(self) -> Array:
        """The rotation as a read-only (3, 3) array (rows: table axes in world coordinates)."""
        return self._rot

    def to_table(self, world_points: npt.ArrayLike) -> Array:
        """World points (..., 3) in table coordinates (same shape)."""
        pts = np.asarray(world_points, dtype=np.float64)
        if pts.shape[-1:] != (3,):
            raise ValueError(f"points must have a last axis of 3, got shape {pts.shape}")
        out: Array = (pts - self._origin) @ self._rot.T
        return out

    def to_world(self, table_points: npt.ArrayLike) -> Array:
        """The inverse of ``to_table``."""
        pts = np.asarray(table_points, dtype=np.float64)
        if pts.shape[-1:] != (3,):
            raise ValueError(f"points must have a last axis of 3, got shape {pts.shape}")
        out: Array = pts @ self._rot + self._origin
        return out

    def to_toml_dict(self) -> dict[str, Any]:
        """A ``[table]`` section: ``origin_mm = [x, y, z]``, ``rotation = [[..], [..], [..]]``."""
        return {
            "origin_mm": list(self.origin_mm),
            "rotation": [list(row) for row in self.rotation],
        }

    def to_toml(self) -> str:
        """A ``[table]`` section (float reprs round-trip exactly through TOML)."""

        def arr(values: Sequence[float]) -> str:
            return "[" + ", ".join(repr(float(v)) for v in values) + "]"

        rows = ",\n    ".join(arr(row) for row in self.rotation)
        return f"[table]\norigin_mm = {arr(self.origin_mm)}\nrotation = [\n    {rows},\n]\n"

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> TableFrame:
        """The inverse of ``to_toml_dict`` (the parsed ``[table]`` section)."""
        unknown = set(d) - {"origin_mm", "rotation"}
        if unknown:
            raise ValueError(f"[table]: unknown keys {sorted(unknown)}")
        for key in ("origin_mm", "rotation"):
            if key not in d:
                raise ValueError(f"[table]: {key} is required")
        origin = d["origin_mm"]
        if not _numbers(origin, 3):
            raise ValueError(f"[table]: origin_mm must be 3 numbers, got {origin!r}")
        rot = d["rotation"]
        if not (isinstance(rot, Sequence) and len(rot) == 3 and all(_numbers(r, 3) for r in rot)):
            raise ValueError(f"[table]: rotation must be 3 rows of 3 numbers, got {rot!r}")
        try:
            return cls.from_arrays(origin, rot)
        except ValueError as exc:
            raise ValueError(f"[table]: {exc}") from None


def _numbers(v: object, n: int) -> bool:
    return (
        isinstance(v, Sequence)
        and not isinstance(v, str)
        and len(v) == n
        and all(isinstance(x, int | float) and not isinstance(x, bool) for x in v)
        and all(math.isfinite(x) for x in v)
    )


def thesis_origin(
    table1: npt.ArrayLike, table2: npt.ArrayLike, table3: npt.ArrayLike, table4: npt.ArrayLike
) -> Array:
    """The thesis' table origin (Source Code 2), defects included: x, y from markers 1 and 4.

    Its coordinates were ``p - origin``, with no rotation.
    """
    p1, p2, p3, p4 = (np.asarray(m, dtype=np.float64) for m in (table1, table2, table3, table4))
    origin = (p1 + p4) / 2
    origin[2] = (p1[2] + p2[2] + p3[2] + p4[2]) / 4
    return origin
