"""Task demonstrations: ``actions.csv``, one row per demonstrated action (docs/demonstrations.md).

A task demonstration (a hand-over: grab, lift, move, place) is an ordinary
demonstration folder whose ``labels.csv`` names each action's rows, plus
``actions.csv``: per action, in order, its label, its first and last human
row, the robot clock time it ended and the robot's haptic state then (joints,
joint torques, gripper position and current). Older readers ignore the file;
``read_demo`` is unchanged. The human post-condition is not stored: it is
``human_postcondition(demo, action)``, computed from ``human.csv`` so there is
one truth.

Layer 1 (numpy only), like ``hrc.demos.format``.
"""

from __future__ import annotations

import io
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import numpy as np
import numpy.typing as npt

from hrc.demos.format import POSITIONS, PRESSURES, Demonstration
from hrc.errors import ConfigError

FloatArray = npt.NDArray[np.float64]

ACTIONS_FILE: Final = "actions.csv"
#: The robot's haptic state, in the order every array and ONNX input uses.
ROBOT_HAPTIC_COLUMNS: Final[tuple[str, ...]] = (
    *(f"j{i}_rad" for i in range(1, 7)),
    *(f"j{i}_torque_nm" for i in range(1, 7)),
    "gripper_pos",
    "gripper_current_a",
)
N_ROBOT_HAPTIC: Final = len(ROBOT_HAPTIC_COLUMNS)
#: The two inputs of the embodiment map (seed Table S3 has two input branches):
#: the arm (joints + torques) and the gripper (position + current).
ARM_SLICE: Final = slice(0, 12)
GRIPPER_SLICE: Final = slice(12, 14)
#: Human post-condition: 5 glove pressures (adc) then 15 fingertip coordinates (mm).
N_HUMAN_POST: Final = 20
#: Rows averaged at an action's end: one glove reading is noisy (±2 adc, 0.5 mm).
POST_ROWS: Final = 5
HEADER: Final[tuple[str, ...]] = (
    "action_n",
    "label",
    "start_row_n",
    "end_row_n",
    "t_end_s",
    *ROBOT_HAPTIC_COLUMNS,
)
_LABEL_RE: Final = re.compile(r"[a-z][a-z0-9_]{0,31}")


@dataclass(frozen=True, eq=False)
class ActionRecord:
    """One demonstrated action: human rows ``start_row..end_row`` (inclusive)."""

    label: str
    start_row: int
    end_row: int
    t_end_s: float
    robot: FloatArray  # (N_ROBOT_HAPTIC,) haptic state when the action ended

    def __post_init__(self) -> None:
        if not _LABEL_RE.fullmatch(self.label):
            raise ConfigError(f"must match [a-z][a-z0-9_]*, got {self.label!r}", key="label")
        if not 0 <= self.start_row <= self.end_row:
            raise ConfigError(f"need 0 <= start <= end, got {self.start_row}..{self.end_row}")
        r = np.array(self.robot, dtype=np.float64)
        if r.shape != (N_ROBOT_HAPTIC,) or not np.all(np.isfinite(r)):
            raise ConfigError(f"robot state must be {N_ROBOT_HAPTIC} finite values", key="robot")
        r.setflags(write=False)
        object.__setattr__(self, "robot", r)


def write_actions(path: str | Path, actions: Sequence[ActionRecord]) -> Path:
    """``actions.csv`` in ``path`` (a demo folder) or at ``path``; numbers as ``repr``."""
    p = Path(path)
    if p.is_dir():
        p = p / ACTIONS_FILE
    buf = io.StringIO()
    buf.write(",".join(HEADER) + "\n")
    for i, a in enumerate(actions):
        cells = [str(i), a.label, str(a.start_row), str(a.end_row), repr(float(a.t_end_s))]
        cells += [repr(float(v)) for v in a.robot.tolist()]
        buf.write(",".join(cells) + "\n")
    p.write_text(buf.getvalue(), encoding="utf-8")
    return p


def _int_cell(cell: str, where: str, key: str) -> int:
    try:
        return int(cell, 10)
    except ValueError:
        raise ConfigError(f"not an integer: {cell!r}", source=where, key=key) from None


def _float_cell(cell: str, where: str, key: str) -> float:
    try:
        v = float(cell)
    except ValueError:
        raise ConfigError(f"not a number: {cell!r}", source=where, key=key) from None
    if not math.isfinite(v):
        raise ConfigError(f"must be finite, got {cell!r}", source=where, key=key)
    return v


def parse_actions(text: str, source: str = ACTIONS_FILE) -> tuple[ActionRecord, ...]:
    """Parse ``actions.csv`` text; every defect is a ConfigError naming the line."""
    lines = text.splitlines()
    if not lines or lines[0].split(",") != list(HEADER):
        raise ConfigError(f"the header must be {','.join(HEADER)!r}", source=f"{source}:1")
    out: list[ActionRecord] = []
    prev_end, prev_t = -1, -math.inf
    for i, raw in enumerate(lines[1:]):
        where = f"{source}:{i + 2}"
        cells = raw.split(",")
        if len(cells) != len(HEADER):
            raise ConfigError(f"{len(cells)} fields, the header has {len(HEADER)}", source=where)
        if _int_cell(cells[0], where, "action_n") != i:
            raise ConfigError(f"must be {i} (actions in order)", source=where, key="action_n")
        if not _LABEL_RE.fullmatch(cells[1]):
            raise ConfigError(f"must match [a-z][a-z0-9_]*, got {cells[1]!r}",
                              source=where, key="label")
        start = _int_cell(cells[2], where, "start_row_n")
        end = _int_cell(cells[3], where, "end_row_n")
        if not prev_end < start <= end:
            raise ConfigError(f"rows {start}..{end} must follow the previous action's "
                              f"{prev_end} and not run backwards", source=where, key="start_row_n")
        t_end = _float_cell(cells[4], where, "t_end_s")
        if not t_end > prev_t:
            raise ConfigError(f"must increase, {t_end!r} after {prev_t!r}",
                              source=where, key="t_end_s")
        robot = [_float_cell(c, where, k) for c, k in zip(cells[5:], HEADER[5:], strict=True)]
        out.append(ActionRecord(cells[1], start, end, t_end, np.array(robot)))
        prev_end, prev_t = end, t_end
    return tuple(out)


def read_actions(path: str | Path) -> tuple[ActionRecord, ...]:
    """The actions of ``actions.csv`` (or of a demo folder's)."""
    p = Path(path)
    if p.is_dir():
        p = p / ACTIONS_FILE
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError("missing (not a task demonstration)", source=str(p)) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read ({exc})", source=str(p)) from exc
    return parse_actions(text, str(p))


def check_actions(demo: Demonstration, actions: Sequence[ActionRecord]) -> None:
    """The actions fit the demo: rows exist and, when labelled, carry the action's label."""
    n = len(demo.human_t_s)
    src = str(demo.path or "")
    for i, a in enumerate(actions):
        if a.end_row >= n:
            raise ConfigError(f"action {i} ends at row {a.end_row}, the demo has {n} rows",
                              source=src)
        if demo.labels is not None and any(
            demo.labels[r] != a.label for r in range(a.start_row, a.end_row + 1)
        ):
            raise ConfigError(f"action {i} ({a.label}): labels.csv disagrees on its rows",
                              source=src)


def human_postcondition(demo: Demonstration, end_row: int, rows: int = POST_ROWS) -> FloatArray:
    """(20,) the human's state at ``end_row``: mean pressures (adc) and fingertips (mm)
    over the ``rows`` rows ending there."""
    if not 0 <= end_row < len(demo.human_t_s):
        raise ConfigError(f"row {end_row} outside 0..{len(demo.human_t_s) - 1}")
    lo = max(0, end_row - rows + 1)
    block = demo.human[lo : end_row + 1]
    out: FloatArray = np.concatenate(
        [block[:, PRESSURES].mean(axis=0), block[:, POSITIONS].mean(axis=0)]
    )
    return out
