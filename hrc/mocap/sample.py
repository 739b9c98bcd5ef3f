"""What a mocap source produces (``MocapSample``) and what a backend reads (``MarkerObservation``).

A backend turns each mocap frame into a ``MarkerObservation``: fingertip
positions in the mocap system's own world frame, which of them the cameras saw,
and optionally the four table markers. The shared pipeline
(``hrc.mocap.source``) maps it to the table frame and fills occluded markers,
which gives the ``MocapSample`` that FRAME datagrams carry.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Final

import numpy as np
import numpy.typing as npt

from hrc.fingers import N_FINGERS
from hrc.wire.constants import MarkerState

N_TABLE_MARKERS: Final[int] = 4
_U32_MAX: Final = 0xFFFFFFFF
_U64_MAX: Final = 0xFFFFFFFFFFFFFFFF

Array = npt.NDArray[np.float64]


def _check_stamp(t_ns: int, frame: int) -> None:
    # bool is an int subclass; a float t_ns would silently lose nanoseconds.
    if not isinstance(t_ns, int) or isinstance(t_ns, bool) or not 0 <= t_ns <= _U64_MAX:
        raise ValueError(f"t_ns must be an int in 0..2^64-1, got {t_ns!r}")
    if not isinstance(frame, int) or isinstance(frame, bool) or not 0 <= frame <= _U32_MAX:
        raise ValueError(f"frame must be an int in 0..2^32-1, got {frame!r}")


@dataclass(frozen=True, slots=True)
class MocapSample:
    """The newest fingertip positions, as a FRAME datagram carries them.

    ``t_ns`` is the human host's ``CLOCK_MONOTONIC`` (ns) when the frame was
    read (for a replay: the recorded value); ``frame`` the mocap system's frame
    number (u32). ``positions`` holds 15 finite floats, thumb xyz .. pinky xyz,
    millimetres in the table frame; ``states`` one ``MarkerState`` per finger
    (SEEN, EXTRAPOLATED by the occlusion filler, or LOST: a held or zero value).
    """

    t_ns: int
    frame: int
    positions: tuple[float, ...]
    states: tuple[MarkerState, ...]

    def __post_init__(self) -> None:
        _check_stamp(self.t_ns, self.frame)
        if len(self.positions) != 3 * N_FINGERS:
            raise ValueError(f"positions needs {3 * N_FINGERS} values, got {len(self.positions)}")
        if not all(isinstance(p, float) and math.isfinite(p) for p in self.positions):
            raise ValueError("positions must be finite floats")
        if len(self.states) != N_FINGERS or not all(
            isinstance(s, MarkerState) for s in self.states
        ):
            raise ValueError(f"states needs {N_FINGERS} MarkerState values, got {self.states!r}")

    @classmethod
    def from_array(
        cls,
        t_ns: int,
        frame: int,
        positions_mm: npt.ArrayLike,
        states: tuple[MarkerState, ...],
    ) -> MocapSample:
        """A sample from a (5, 3) array (any float dtype)."""
        p = np.asarray(positions_mm, dtype=np.float64)
        if p.shape != (N_FINGERS, 3):
            raise ValueError(f"positions must have shape ({N_FINGERS}, 3), got {p.shape}")
        return cls(t_ns, frame, tuple(float(v) for v in p.ravel()), states)

    def positions_mm(self) -> npt.NDArray[np.float32]:
        """Fingertip positions as a (5, 3) float32 array (table frame, mm), as on the wire."""
        return np.asarray(self.positions, dtype=np.float32).reshape(N_FINGERS, 3)


def _frozen(a: npt.ArrayLike, shape: tuple[int, int], name: str) -> Array:
    out = np.array(a, dtype=np.float64)  # a copy: the caller's buffer may be reused
    if out.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {out.shape}")
    out.flags.writeable = False
    return out


@dataclass(frozen=True, slots=True, eq=False)
class MarkerObservation:
    """One mocap frame as the backend read it, before table mapping and filling.

    ``world`` is (5, 3) float64, mm, in the mocap system's world frame;
    ``visible[k]`` says whether finger ``k``'s marker was seen. Values of
    markers that were not seen are meaningless (Vicon reports zeros) and are
    never used. ``table_markers`` is (4, 3), the markers table1..table4 in the
    world frame, when the backend read them and all four were seen, else
    ``None``. The arrays are read-only copies.
    """

    t_ns: int
    frame: int
    world: Array
    visible: tuple[bool, ...]
    table_markers: Array | None = field(default=None)

    def __post_init__(self) -> None:
        _check_stamp(self.t_ns, self.frame)
        object.__setattr__(self, "world", _frozen(self.world, (N_FINGERS, 3), "world"))
        if len(self.visible) != N_FINGERS or not all(isinstance(v, bool) for v in self.visible):
            raise ValueError(f"visible needs {N_FINGERS} bools, got {self.visible!r}")
        seen = np.asarray(self.visible, dtype=bool)
        if not np.isfinite(self.world[seen]).all():
            raise ValueError("positions of visible markers must be finite")
        if self.table_markers is not None:
            t = _frozen(self.table_markers, (N_TABLE_MARKERS, 3), "table_markers")
            if not np.isfinite(t).all():
                raise ValueError("table_markers must be finite (pass None when one is occluded)")
            object.__setattr__(self, "table_markers", t)
