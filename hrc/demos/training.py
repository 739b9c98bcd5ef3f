"""Robot responses from demonstrations: the robot.csv segments a ProMP is fitted on.

By default each demo contributes its arm's motion span (``onset.motion_span``:
from the motion onset to rest), so the ProMP's phase 0 is the moment the arm
starts and its phase 1 the moment it rests, whatever the demo's stands;
``whole=True`` takes every row of robot.csv instead.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from hrc.demos.format import Demonstration
from hrc.demos.onset import motion_span
from hrc.errors import ConfigError
from hrc.robot.promp import DT, ProMP, fit_promp

FloatArray = npt.NDArray[np.float64]


def response_segment(demo: Demonstration, *, whole: bool = False) -> FloatArray:
    """(N, 7) rows of robot.csv: the motion span, or everything with ``whole``."""
    if whole:
        return np.asarray(demo.robot_q, dtype=np.float64)
    span = motion_span(demo.robot_t_s, demo.robot_q)
    if span is None:
        raise ConfigError("the arm never moves: no response to learn", source=str(demo.path))
    return np.asarray(demo.robot_q[span.start : span.end + 1], dtype=np.float64)


def check_rate(demo: Demonstration, dt: float = DT) -> None:
    """The ProMP's time base is 250 Hz: refuse robot rows at another rate."""
    if len(demo.robot_t_s) > 1:
        step = float(np.median(np.diff(demo.robot_t_s)))
        if abs(step - dt) > 0.1 * dt:
            raise ConfigError(
                f"robot rows are {step * 1e3:.2f} ms apart, the ProMP needs {dt * 1e3:g} ms",
                source=str(demo.path),
            )


def train_promp(
    demos: Sequence[Demonstration], *, whole: bool = False, n_basis: int = 15
) -> tuple[ProMP, list[FloatArray]]:
    """Fit one ProMP on the demos' responses; all demos must show the same gesture."""
    if not demos:
        raise ConfigError("no demonstrations given")
    gestures = sorted({d.gesture for d in demos})
    if len(gestures) > 1:
        raise ConfigError(f"demonstrations of several gestures {gestures}: pick one (--gesture)")
    for d in demos:
        check_rate(d)
    segments = [response_segment(d, whole=whole) for d in demos]
    return fit_promp(segments, dt=DT, n_basis=n_basis), segments
