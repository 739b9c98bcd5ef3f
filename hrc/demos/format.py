"""The on-disk demonstration format: one folder per demonstration (docs/demonstrations.md).

A demonstration folder holds ``human.csv`` (the FRAMEs as the robot received
them), ``robot.csv`` (joint states at 250 Hz on the same clock), ``meta.json``
and, once labelled, ``labels.csv``. Every CSV header names its column with a
unit suffix; integer columns must hold integers. Reading checks everything and
raises ``ConfigError`` naming the file, line and column of the first problem,
so a hand-edited or truncated file never reaches training half-read.

Numbers are written with ``repr`` (shortest round-trip form), so a write/read
round trip gives bit-identical arrays.
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np
import numpy.typing as npt

from hrc import __version__
from hrc.errors import ConfigError
from hrc.fingers import FINGERS
from hrc.wire import FrameDatagram, FrameFlags

FloatArray = npt.NDArray[np.float64]

FORMAT_NAME: Final = "hrc.demo"
FORMAT_VERSION: Final = 1
HUMAN_FILE: Final = "human.csv"
ROBOT_FILE: Final = "robot.csv"
META_FILE: Final = "meta.json"
LABELS_FILE: Final = "labels.csv"
STAND: Final = "stand"
CLOCK: Final = "robot_monotonic"

#: The time column of both CSVs: the robot host's CLOCK_MONOTONIC, seconds.
TIME_COLUMN: Final = "t_s"
#: human.csv after ``t_s``, in order: what ``Demonstration.human`` holds.
HUMAN_COLUMNS: Final[tuple[str, ...]] = (
    "session_id",
    "seq_n",
    "t_glove_ns",
    "mocap_frame_n",
    "mocap_age_ms",
    *(f"{f}_{a}_mm" for f in FINGERS for a in "xyz"),
    *(f"{f}_pressure_adc" for f in FINGERS),
    *(f"{f}_state_code" for f in FINGERS),
    "flags_code",
    "glove_missed_n",
)
#: robot.csv after ``t_s``: 6 joints (rad) and the gripper (xArm units 0..850).
ROBOT_COLUMNS: Final[tuple[str, ...]] = (*(f"j{i}_rad" for i in range(1, 7)), "gripper_pos")
N_ROBOT: Final = len(ROBOT_COLUMNS)

# Column slices of Demonstration.human, for readers.
COL_SESSION: Final = 0
COL_SEQ: Final = 1
COL_T_GLOVE: Final = 2
COL_MOCAP_FRAME: Final = 3
COL_MOCAP_AGE: Final = 4
POSITIONS: Final = slice(5, 20)
PRESSURES: Final = slice(20, 25)
STATES: Final = slice(25, 30)
COL_FLAGS: Final = 30
COL_GLOVE_MISSED: Final = 31

UNITS: Final[dict[str, str]] = {
    "t_s": "s, robot CLOCK_MONOTONIC",
    "session_id": "id, the human daemon's session (u32)",
    "seq_n": "n, FRAME sequence number (u32)",
    "t_glove_ns": "ns, human host CLOCK_MONOTONIC when the glove frame was read",
    "mocap_frame_n": "n, mocap system frame number (u32), 0 without mocap",
    "mocap_age_ms": "ms, t_glove - t_mocap of the carried sample; nan without mocap",
    **{f"{f}_{a}_mm": "mm, table frame" for f in FINGERS for a in "xyz"},
    **{f"{f}_pressure_adc": "adc, glove reading 0..255" for f in FINGERS},
    **{f"{f}_state_code": "code, 0 seen, 1 extrapolated, 2 lost" for f in FINGERS},
    "flags_code": "code, FRAME flags: 1 mocap none, 2 mocap stale, 4 glove resync",
    "glove_missed_n": "n, glove messages lost just before this frame (0..255)",
    **{f"j{i}_rad": "rad" for i in range(1, 7)},
    "gripper_pos": "pos, xArm gripper position 0 (closed)..850 (open)",
}

_U32: Final = 0xFFFFFFFF
# float64 holds every integer up to 2**53 exactly (104 days of ns).
_EXACT_INT: Final = 2**53
# Per integer column: the allowed range.
_INT_RANGES: Final[dict[str, tuple[int, int]]] = {
    "session_id": (1, _U32),
    "seq_n": (0, _U32),
    "t_glove_ns": (0, _EXACT_INT),
    "mocap_frame_n": (0, _U32),
    **{f"{f}_pressure_adc": (0, 255) for f in FINGERS},
    **{f"{f}_state_code": (0, 2) for f in FINGERS},
    "flags_code": (0, 7),
    "glove_missed_n": (0, 255),
}
_NAN_OK: Final = frozenset({"mocap_age_ms"})
_LABEL_RE: Final = re.compile(r"[a-z][a-z0-9_]{0,31}")
MAX_ROWS: Final = 250 * 3600 * 4  # four hours at 250 Hz: a bigger file is not a demo


def _meta_error(path: Path, key: str, problem: str) -> ConfigError:
    return ConfigError(problem, source=str(path), key=key)


@dataclass(frozen=True)
class DemoMeta:
    """``meta.json`` (docs/demonstrations.md). ``extra`` keeps unknown keys for round trips."""

    gesture: str
    human_rate_hz: float
    robot_rate_hz: float = 250.0
    clock: str = CLOCK
    units: Mapping[str, str] = field(default_factory=lambda: dict(UNITS))
    software_version: str = f"hrc {__version__}"
    calibration: Mapping[str, Any] = field(default_factory=dict)
    created: str = ""
    extra: Mapping[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "gesture": self.gesture,
            "human_rate_hz": self.human_rate_hz,
            "robot_rate_hz": self.robot_rate_hz,
            "clock": self.clock,
            "units": dict(self.units),
            "software_version": self.software_version,
            "calibration": dict(self.calibration),
            "created": self.created,
        }
        out.update({k: v for k, v in self.extra.items() if k not in out})
        return out

    @classmethod
    def from_json(cls, obj: object, path: Path) -> DemoMeta:
        if not isinstance(obj, dict):
            raise _meta_error(path, "", "must be a JSON object")
        if obj.get("format") != FORMAT_NAME or obj.get("version") != FORMAT_VERSION:
            raise _meta_error(
                path,
                "format",
                f"format/version must be {FORMAT_NAME!r}/{FORMAT_VERSION}, "
                f"got {obj.get('format')!r}/{obj.get('version')!r}",
            )
        gesture = obj.get("gesture")
        if not (isinstance(gesture, str) and _LABEL_RE.fullmatch(gesture)):
            raise _meta_error(path, "gesture", f"must be a lower-case name, got {gesture!r}")
        rates: dict[str, float] = {}
        for key in ("human_rate_hz", "robot_rate_hz"):
            v = obj.get(key)
            if not (isinstance(v, int | float) and not isinstance(v, bool) and 0 < v < 1e6):
                raise _meta_error(path, key, f"must be a number > 0, got {v!r}")
            rates[key] = float(v)
        for key in ("clock", "software_version", "created"):
            if not isinstance(obj.get(key), str):
                raise _meta_error(path, key, f"must be a string, got {obj.get(key)!r}")
        if obj["clock"] != CLOCK:
            raise _meta_error(path, "clock", f"must be {CLOCK!r}, got {obj['clock']!r}")
        units = obj.get("units")
        if not (isinstance(units, dict) and all(isinstance(v, str) for v in units.values())):
            raise _meta_error(path, "units", "must be an object of strings")
        calibration = obj.get("calibration")
        if not isinstance(calibration, dict):
            raise _meta_error(path, "calibration", "must be an object")
        known = {
            "format",
            "version",
            "gesture",
            "human_rate_hz",
            "robot_rate_hz",
            "clock",
            "units",
            "software_version",
            "calibration",
            "created",
        }
        return cls(
            gesture=gesture,
            human_rate_hz=rates["human_rate_hz"],
            robot_rate_hz=rates["robot_rate_hz"],
            clock=obj["clock"],
            units=dict(units),
            software_version=obj["software_version"],
            calibration=dict(calibration),
            created=obj["created"],
            extra={k: v for k, v in obj.items() if k not in known},
        )


@dataclass(frozen=True, eq=False)  # eq on arrays would be ambiguous
class Demonstration:
    """One demonstration in memory (docs/demonstrations.md).

    ``human`` rows are ``HUMAN_COLUMNS``; ``robot_q`` is ``ROBOT_COLUMNS``.
    Both time bases are the robot's monotonic clock (s). ``labels`` holds one
    label per human row, or ``None`` before labelling. The 21 intent features
    are ``hrc.demos.features.intent_features(demo)`` (a layer above this one).
    """

    meta: DemoMeta
    human_t_s: FloatArray
    human: FloatArray
    robot_t_s: FloatArray
    robot_q: FloatArray
    labels: tuple[str, ...] | None = None
    path: Path | None = None

    def __post_init__(self) -> None:
        checks = (
            ("human_t_s", self.human_t_s, 1),
            ("human", self.human, 2),
            ("robot_t_s", self.robot_t_s, 1),
            ("robot_q", self.robot_q, 2),
        )
        for name, a, ndim in checks:
            arr = np.array(a, dtype=np.float64)  # a read-only copy
            if arr.ndim != ndim:
                raise ConfigError(f"must be {ndim}-D, got shape {arr.shape}", key=name)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        t, m = len(self.human_t_s), len(self.robot_t_s)
        if self.human.shape != (t, len(HUMAN_COLUMNS)):
            raise ConfigError(f"must be ({t}, {len(HUMAN_COLUMNS)})", key="human")
        if self.robot_q.shape != (m, N_ROBOT):
            raise ConfigError(f"must be ({m}, {N_ROBOT})", key="robot_q")
        if self.labels is not None:
            object.__setattr__(self, "labels", tuple(self.labels))
            if len(self.labels) != t:
                raise ConfigError(f"{len(self.labels)} labels for {t} human rows", key="labels")
            for lab in self.labels:
                _check_label(lab, "labels")

    @property
    def gesture(self) -> str:
        return self.meta.gesture

    @property
    def pressures(self) -> npt.NDArray[np.int64]:
        """(T, 5) glove readings 0..255."""
        return self.human[:, PRESSURES].astype(np.int64)

    @property
    def positions_mm(self) -> FloatArray:
        """(T, 5, 3) fingertips, table frame, mm."""
        return self.human[:, POSITIONS].reshape(-1, len(FINGERS), 3)

    @property
    def marker_states(self) -> npt.NDArray[np.int64]:
        """(T, 5) marker states (0 seen, 1 extrapolated, 2 lost)."""
        return self.human[:, STATES].astype(np.int64)

    @property
    def t_glove_ns(self) -> npt.NDArray[np.int64]:
        return self.human[:, COL_T_GLOVE].astype(np.int64)

    def with_labels(self, labels: Sequence[str] | None) -> Demonstration:
        return Demonstration(
            self.meta,
            self.human_t_s,
            self.human,
            self.robot_t_s,
            self.robot_q,
            None if labels is None else tuple(labels),
            self.path,
        )


def frame_row(f: FrameDatagram) -> list[float]:
    """The ``human`` row (``HUMAN_COLUMNS``) of one received FRAME: what a recorder writes."""
    no_mocap = bool(f.flags & FrameFlags.MOCAP_NONE)
    age = math.nan if no_mocap else (f.t_glove_ns - f.t_mocap_ns) / 1e6
    return [
        float(f.session_id),
        float(f.seq),
        float(f.t_glove_ns),
        float(f.mocap_frame),
        age,
        *f.positions,
        *(float(p) for p in f.pressures),
        *(float(int(s)) for s in f.marker_states),
        float(int(f.flags)),
        float(f.glove_missed),
    ]


def _check_label(lab: object, where: str) -> str:
    if not (isinstance(lab, str) and _LABEL_RE.fullmatch(lab)):
        raise ConfigError(f"label must match [a-z][a-z0-9_]*, got {lab!r}", key=where)
    return lab


# -- CSV ------------------------------------------------------------------------------


def _fmt(v: float, integer: bool) -> str:
    if integer:
        return str(int(v))
    return "nan" if math.isnan(v) else repr(float(v))


def _write_csv(path: Path, header: Sequence[str], t: FloatArray, data: FloatArray) -> None:
    integer = [c in _INT_RANGES for c in header[1:]]
    buf = io.StringIO()
    buf.write(",".join(header) + "\n")
    for ti, row in zip(t.tolist(), data.tolist(), strict=True):
        cells = [repr(float(ti))]
        cells += [_fmt(v, i) for v, i in zip(row, integer, strict=True)]
        buf.write(",".join(cells) + "\n")
    path.write_text(buf.getvalue(), encoding="utf-8")


def _parse_cell(cell: str, column: str, src: str, line: int) -> float:
    where = f"{src}:{line}"
    rng = _INT_RANGES.get(column)
    if rng is not None:
        try:
            iv = int(cell, 10)
        except ValueError:
            raise ConfigError(f"not an integer: {cell!r}", source=where, key=column) from None
        if not rng[0] <= iv <= rng[1]:
            raise ConfigError(
                f"{iv} is outside {rng[0]}..{rng[1]}", source=where, key=column
            ) from None
        return float(iv)
    try:
        v = float(cell)
    except ValueError:
        raise ConfigError(f"not a number: {cell!r}", source=where, key=column) from None
    if math.isnan(v) and column in _NAN_OK:
        return v
    if not math.isfinite(v):
        raise ConfigError(f"must be finite, got {cell!r}", source=where, key=column)
    return v


def _read_csv(path: Path, header: Sequence[str]) -> tuple[FloatArray, FloatArray]:
    src = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError("missing", source=src) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read ({exc})", source=src) from exc
    lines = text.splitlines()
    if not lines:
        raise ConfigError("empty file: needs the header line", source=f"{src}:1")
    got = lines[0].split(",")
    if got != list(header):
        bad = next(
            (i for i, (a, b) in enumerate(zip(got, header, strict=False)) if a != b),
            min(len(got), len(header)),
        )
        want = header[bad] if bad < len(header) else "(end of line)"
        found = got[bad] if bad < len(got) else "(end of line)"
        raise ConfigError(
            f"header column {bad + 1} must be {want!r}, got {found!r}", source=f"{src}:1"
        )
    if len(lines) - 1 > MAX_ROWS:
        raise ConfigError(f"{len(lines) - 1} rows, more than {MAX_ROWS}", source=src)
    n = len(header)
    out = np.empty((len(lines) - 1, n), dtype=np.float64)
    prev_t = -math.inf
    for i, raw in enumerate(lines[1:]):
        line = i + 2
        cells = raw.split(",")
        if len(cells) != n:
            raise ConfigError(f"{len(cells)} fields, the header has {n}", source=f"{src}:{line}")
        for j, (cell, column) in enumerate(zip(cells, header, strict=True)):
            out[i, j] = _parse_cell(cell.strip(), column, src, line)
        if not out[i, 0] > prev_t:
            raise ConfigError(
                f"time must increase, {out[i, 0]!r} after {prev_t!r}",
                source=f"{src}:{line}",
                key=TIME_COLUMN,
            )
        prev_t = out[i, 0]
    t: FloatArray = out[:, 0].copy()
    data: FloatArray = out[:, 1:].copy()
    return t, data


def write_labels(path: str | Path, labels: Sequence[str]) -> Path:
    """``labels.csv``: header ``row_n,label``, one line per human row in order."""
    p = Path(path)
    if p.is_dir():
        p = p / LABELS_FILE
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(("row_n", "label"))
    for i, lab in enumerate(labels):
        w.writerow((i, _check_label(lab, f"row {i}")))
    p.write_text(buf.getvalue(), encoding="utf-8")
    return p


def read_labels(path: str | Path) -> tuple[str, ...]:
    """The labels of ``labels.csv`` (or of a demo folder's); ConfigError naming the line."""
    p = Path(path)
    if p.is_dir():
        p = p / LABELS_FILE
    src = str(p)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError("missing", source=src) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read ({exc})", source=src) from exc
    lines = text.splitlines()
    if not lines or lines[0] != "row_n,label":
        raise ConfigError("the header must be 'row_n,label'", source=f"{src}:1")
    out: list[str] = []
    for i, raw in enumerate(lines[1:]):
        where = f"{src}:{i + 2}"
        cells = raw.split(",")
        if len(cells) != 2:
            raise ConfigError(f"{len(cells)} fields, need 2", source=where)
        if cells[0] != str(i):
            raise ConfigError(
                f"must be {i} (rows in order), got {cells[0]!r}", source=where, key="row_n"
            )
        if not _LABEL_RE.fullmatch(cells[1]):
            raise ConfigError(
                f"must match [a-z][a-z0-9_]*, got {cells[1]!r}", source=where, key="label"
            )
        out.append(cells[1])
    return tuple(out)


def span_labels(n_rows: int, gesture: str, start: int, end: int) -> tuple[str, ...]:
    """The thesis' labelling: rows ``start..end`` (inclusive, 0-based) are ``gesture``,
    every other row ``stand``."""
    _check_label(gesture, "gesture")
    if not 0 <= start <= end < n_rows:
        raise ConfigError(f"need 0 <= start <= end < {n_rows} rows, got {start}..{end}")
    return tuple(gesture if start <= i <= end else STAND for i in range(n_rows))


# -- folders --------------------------------------------------------------------------


def read_demo(path: str | Path) -> Demonstration:
    """A demonstration folder; every defect raises ConfigError naming file, line, column."""
    p = Path(path)
    if not p.is_dir():
        raise ConfigError("not a demonstration folder", source=str(p))
    meta_path = p / META_FILE
    try:
        obj = json.loads(meta_path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError("missing", source=str(meta_path)) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read ({exc})", source=str(meta_path)) from exc
    except ValueError as exc:
        raise ConfigError(f"not JSON ({exc})", source=str(meta_path)) from exc
    meta = DemoMeta.from_json(obj, meta_path)
    h_t, human = _read_csv(p / HUMAN_FILE, (TIME_COLUMN, *HUMAN_COLUMNS))
    r_t, robot = _read_csv(p / ROBOT_FILE, (TIME_COLUMN, *ROBOT_COLUMNS))
    labels: tuple[str, ...] | None = None
    if (p / LABELS_FILE).exists():
        labels = read_labels(p / LABELS_FILE)
        if len(labels) != len(h_t):
            raise ConfigError(
                f"{len(labels)} labels for {len(h_t)} rows of {HUMAN_FILE}",
                source=str(p / LABELS_FILE),
            )
    return Demonstration(meta, h_t, human, r_t, robot, labels, p)


def write_demo(path: str | Path, demo: Demonstration) -> Path:
    """Write ``demo`` as a folder at ``path`` (created; existing files replaced).

    ``labels.csv`` is written when ``demo.labels`` is set and removed when not,
    so the folder always says what the object says.
    """
    p = Path(path)
    p.mkdir(parents=True, exist_ok=True)
    (p / META_FILE).write_text(
        json.dumps(demo.meta.to_json(), indent=2, allow_nan=False) + "\n", encoding="utf-8"
    )
    _write_csv(p / HUMAN_FILE, (TIME_COLUMN, *HUMAN_COLUMNS), demo.human_t_s, demo.human)
    _write_csv(p / ROBOT_FILE, (TIME_COLUMN, *ROBOT_COLUMNS), demo.robot_t_s, demo.robot_q)
    if demo.labels is not None:
        write_labels(p / LABELS_FILE, demo.labels)
    else:
        (p / LABELS_FILE).unlink(missing_ok=True)
    return p


def is_demo_dir(path: Path) -> bool:
    return (path / META_FILE).is_file()


def demo_dirs(paths: Iterable[str | Path]) -> list[Path]:
    """Each path a demo folder or a folder of demo folders (those taken sorted by name)."""
    out: list[Path] = []
    for item in paths:
        p = Path(item)
        if is_demo_dir(p):
            out.append(p)
        elif p.is_dir():
            found = sorted(c for c in p.iterdir() if c.is_dir() and is_demo_dir(c))
            if not found:
                raise ConfigError("neither a demonstration nor a folder of them", source=str(p))
            out.extend(found)
        else:
            raise ConfigError("no such folder", source=str(p))
    return out


def read_demos(paths: Iterable[str | Path]) -> list[Demonstration]:
    """``read_demo`` of every folder ``demo_dirs`` finds, in order."""
    return [read_demo(p) for p in demo_dirs(paths)]
