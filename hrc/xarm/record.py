"""The emulator's command recording as CSV or .npz, and back.

CSV: one header row naming each column with its unit, then one row per
command. ``j1..j7, speed, acc, mvtime`` hold a ``move_servoj`` (29) command's
values and are empty for other commands, whose decoded values go to ``args``
(space-separated). Floats are written with ``repr`` so a round trip is exact.

.npz: the same columns as arrays (``t_ns`` int64, ``trans_id`` int32, ``code``
int16, ``name``/``outcome``/``args`` strings, ``servo`` (N, 10) float64 with NaN
for non-servo rows, ``implied_speed`` float64), plus ``columns`` naming the
servo block and ``is_servo`` marking the rows that use it.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from hrc.errors import DecodeError
from hrc.xarm.controller import CommandRecord

SERVO_CODE = 29
SERVO_COLUMNS: tuple[str, ...] = (
    "j1[rad]",
    "j2[rad]",
    "j3[rad]",
    "j4[rad]",
    "j5[rad]",
    "j6[rad]",
    "j7[rad]",
    "speed[rad/s]",
    "acc[rad/s^2]",
    "mvtime[s]",
)
HEAD_COLUMNS: tuple[str, ...] = ("t_ns[ns]", "trans_id[-]", "code[-]", "name[-]", "outcome[-]")
TAIL_COLUMNS: tuple[str, ...] = ("implied_speed[rad/s]", "args[-]")
CSV_HEADER: tuple[str, ...] = HEAD_COLUMNS + SERVO_COLUMNS + TAIL_COLUMNS
N_SERVO = len(SERVO_COLUMNS)


def _is_servo(r: CommandRecord) -> bool:
    return r.code == SERVO_CODE and len(r.values) == N_SERVO


def _fmt(x: float) -> str:
    return "" if math.isnan(x) else repr(float(x))


def _parse_float(s: str, where: str) -> float:
    if s == "":
        return math.nan
    try:
        return float(s)
    except ValueError as exc:
        raise DecodeError("bad_value", f"{where}: {s!r} is not a number") from exc


def write_csv(path: str | Path, records: Iterable[CommandRecord]) -> None:
    Path(path).write_text(records_to_csv(records), encoding="utf-8")


def records_to_csv(records: Iterable[CommandRecord]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_HEADER)
    for r in records:
        servo = r.values if _is_servo(r) else ()
        args = "" if servo else " ".join(repr(float(v)) for v in r.values)
        w.writerow(
            [r.t_ns, r.trans_id, r.code, r.name, r.outcome]
            + ([repr(float(v)) for v in servo] if servo else [""] * N_SERVO)
            + [_fmt(r.implied_speed), args]
        )
    return buf.getvalue()


def read_csv(path: str | Path) -> list[CommandRecord]:
    return records_from_csv(Path(path).read_text(encoding="utf-8"))


def records_from_csv(text: str) -> list[CommandRecord]:
    rows = list(csv.reader(io.StringIO(text)))
    if not rows or tuple(rows[0]) != CSV_HEADER:
        raise DecodeError("bad_header", "not an xArm command recording (header differs)")
    out: list[CommandRecord] = []
    for n, row in enumerate(rows[1:], start=2):
        if len(row) != len(CSV_HEADER):
            raise DecodeError("bad_row", f"line {n}: {len(row)} fields, expected {len(CSV_HEADER)}")
        where = f"line {n}"
        try:
            t_ns, trans_id, code = int(row[0]), int(row[1]), int(row[2])
        except ValueError as exc:
            raise DecodeError(
                "bad_value", f"{where}: t_ns, trans_id and code are integers"
            ) from exc
        servo_cells = row[5 : 5 + N_SERVO]
        implied = _parse_float(row[5 + N_SERVO], where)
        args = row[6 + N_SERVO]
        if any(c != "" for c in servo_cells):
            values = tuple(_parse_float(c, where) for c in servo_cells)
        else:
            values = tuple(_parse_float(a, where) for a in args.split())
        out.append(CommandRecord(t_ns, trans_id, code, row[3], row[4], values, implied))
    return out


def write_npz(path: str | Path, records: Sequence[CommandRecord]) -> None:
    n = len(records)
    servo = np.full((n, N_SERVO), np.nan)
    is_servo = np.zeros(n, dtype=np.bool_)
    args: list[str] = []
    for i, r in enumerate(records):
        if _is_servo(r):
            servo[i] = r.values
            is_servo[i] = True
            args.append("")
        else:
            args.append(" ".join(repr(float(v)) for v in r.values))
    with Path(path).open("wb") as f:
        np.savez(
            f,
            t_ns=np.array([r.t_ns for r in records], dtype=np.int64),
            trans_id=np.array([r.trans_id for r in records], dtype=np.int32),
            code=np.array([r.code for r in records], dtype=np.int16),
            name=np.array([r.name for r in records], dtype=np.str_),
            outcome=np.array([r.outcome for r in records], dtype=np.str_),
            servo=servo,
            is_servo=is_servo,
            implied_speed=np.array([r.implied_speed for r in records], dtype=np.float64),
            args=np.array(args, dtype=np.str_),
            columns=np.array(SERVO_COLUMNS, dtype=np.str_),
        )


_NPZ_KEYS = (
    "t_ns",
    "trans_id",
    "code",
    "name",
    "outcome",
    "servo",
    "is_servo",
    "implied_speed",
    "args",
)


def read_npz(path: str | Path) -> list[CommandRecord]:
    try:
        data = np.load(Path(path), allow_pickle=False)
    except (ValueError, OSError) as exc:
        raise DecodeError("bad_file", f"{path}: not an .npz file ({exc})") from exc
    with data:
        missing = [k for k in _NPZ_KEYS if k not in data.files]
        if missing:
            raise DecodeError("bad_file", f"{path}: missing arrays {missing}")
        cols = {k: data[k] for k in _NPZ_KEYS}
    n = len(cols["t_ns"])
    if any(len(v) != n for v in cols.values()) or cols["servo"].shape != (n, N_SERVO):
        raise DecodeError("bad_file", f"{path}: arrays of different lengths")
    out: list[CommandRecord] = []
    for i in range(n):
        if cols["is_servo"][i]:
            values = tuple(float(v) for v in cols["servo"][i])
        else:
            values = tuple(_parse_float(a, f"row {i}") for a in str(cols["args"][i]).split())
        out.append(
            CommandRecord(
                int(cols["t_ns"][i]),
                int(cols["trans_id"][i]),
                int(cols["code"][i]),
                str(cols["name"][i]),
                str(cols["outcome"][i]),
                values,
                float(cols["implied_speed"][i]),
            )
        )
    return out


def write_records(path: str | Path, records: Sequence[CommandRecord]) -> None:
    """Write by suffix: ``.csv`` or ``.npz``."""
    suffix = Path(path).suffix.lower()
    if suffix == ".csv":
        write_csv(path, records)
    elif suffix == ".npz":
        write_npz(path, records)
    else:
        raise ValueError(f"{path}: the recording must end in .csv or .npz")


def read_records(path: str | Path) -> list[CommandRecord]:
    suffix = Path(path).suffix.lower()
    if suffix == ".csv":
        return read_csv(path)
    if suffix == ".npz":
        return read_npz(path)
    raise ValueError(f"{path}: the recording must end in .csv or .npz")
