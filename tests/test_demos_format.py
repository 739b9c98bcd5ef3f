"""The demonstration folder format: exact round trips, clear errors naming file and line."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hrc.demos.format import (
    HUMAN_COLUMNS,
    HUMAN_FILE,
    META_FILE,
    ROBOT_COLUMNS,
    DemoMeta,
    Demonstration,
    read_demo,
    read_demos,
    read_labels,
    span_labels,
    write_demo,
    write_labels,
)
from hrc.errors import ConfigError

_INT_MAX = {
    "session_id": 0xFFFFFFFF,
    "seq_n": 0xFFFFFFFF,
    "t_glove_ns": 2**53,
    "mocap_frame_n": 0xFFFFFFFF,
    "flags_code": 7,
    "glove_missed_n": 255,
}


def _int_max(col: str) -> int | None:
    if col in _INT_MAX:
        return _INT_MAX[col]
    if col.endswith("_pressure_adc"):
        return 255
    if col.endswith("_state_code"):
        return 2
    return None


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@st.composite
def demos(draw: st.DrawFn) -> Demonstration:
    t_rows = draw(st.integers(1, 6))
    m_rows = draw(st.integers(1, 6))
    cols = []
    for c in HUMAN_COLUMNS:
        hi = _int_max(c)
        if hi is not None:
            lo = 1 if c == "session_id" else 0
            vals = draw(st.lists(st.integers(lo, hi), min_size=t_rows, max_size=t_rows))
        elif c == "mocap_age_ms":
            vals = draw(st.lists(finite | st.just(math.nan), min_size=t_rows, max_size=t_rows))
        else:
            vals = draw(st.lists(finite, min_size=t_rows, max_size=t_rows))
        cols.append([float(v) for v in vals])
    human = np.array(cols, dtype=np.float64).T

    # Strictly increasing times: cumulative positive steps from a start.
    def times(n: int) -> np.ndarray:
        start = draw(st.floats(-1e6, 1e6))
        steps = draw(st.lists(st.floats(1e-3, 10.0), min_size=n, max_size=n))
        return start + np.cumsum(steps)

    robot = np.array(
        draw(st.lists(st.lists(finite, min_size=7, max_size=7), min_size=m_rows, max_size=m_rows))
    )
    labels = draw(
        st.none()
        | st.lists(st.sampled_from(["stand", "wave", "grab"]), min_size=t_rows, max_size=t_rows)
    )
    meta = DemoMeta(
        gesture="wave",
        human_rate_hz=87.0,
        calibration={"table": {"x": [1.5]}},
        created="2025-01-06T09:00:00+00:00",
        extra={"operator": "ab"},
    )
    return Demonstration(
        meta, times(t_rows), human, times(m_rows), robot, None if labels is None else tuple(labels)
    )


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and bool(np.all((a == b) | (np.isnan(a) & np.isnan(b))))


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(demo=demos())
def test_round_trip_is_exact(tmp_path: Path, demo: Demonstration) -> None:
    p = write_demo(tmp_path / "d", demo)
    back = read_demo(p)
    assert _same(back.human, demo.human)
    assert _same(back.robot_q, demo.robot_q)
    assert np.array_equal(back.human_t_s, demo.human_t_s)
    assert np.array_equal(back.robot_t_s, demo.robot_t_s)
    assert back.labels == demo.labels
    assert back.meta == demo.meta
    assert back.path == p


def _small(tmp_path: Path) -> Path:
    human = np.zeros((3, len(HUMAN_COLUMNS)))
    human[:, 0] = 7
    meta = DemoMeta(gesture="grab", human_rate_hz=87.0)
    demo = Demonstration(
        meta, np.array([1.0, 2.0, 3.0]), human, np.array([1.0, 1.004]), np.zeros((2, 7))
    )
    return write_demo(tmp_path / "demo", demo)


def _replace_line(path: Path, line: int, new: str) -> None:
    lines = path.read_text().splitlines()
    lines[line - 1] = new
    path.write_text("\n".join(lines) + "\n")


def test_headers_name_every_column_with_its_unit(tmp_path: Path) -> None:
    p = _small(tmp_path)
    header = (p / HUMAN_FILE).read_text().splitlines()[0].split(",")
    assert header == ["t_s", *HUMAN_COLUMNS]
    units = json.loads((p / META_FILE).read_text())["units"]
    for col in (*header, *ROBOT_COLUMNS):
        assert col in units
        assert col.rsplit("_", 1)[1] in {
            "s",
            "ns",
            "ms",
            "mm",
            "adc",
            "code",
            "n",
            "id",
            "rad",
            "pos",
        }


@pytest.mark.parametrize(
    ("column", "value", "why"),
    [
        (3, "1.5", "not an integer"),
        (22, "256", "outside 0..255"),
        (7, "abc", "not a number"),
        (7, "inf", "must be finite"),
        (1, "nan", "must be finite"),
    ],
)
def test_bad_cell_names_file_line_and_column(
    tmp_path: Path, column: int, value: str, why: str
) -> None:
    p = _small(tmp_path)
    f = p / HUMAN_FILE
    cells = f.read_text().splitlines()[2].split(",")
    cells[column - 1] = value
    _replace_line(f, 3, ",".join(cells))
    with pytest.raises(ConfigError) as e:
        read_demo(p)
    msg = str(e.value)
    assert f"{f}:3" in msg
    assert why in msg
    assert (["t_s", *HUMAN_COLUMNS][column - 1]) in msg


@given(st.integers(2, 4), st.text(min_size=0, max_size=40))
@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
def test_garbage_lines_are_rejected_with_their_line_number(
    tmp_path: Path, line: int, text: str
) -> None:
    p = tmp_path / f"g{abs(hash((line, text)))}"
    src = _small(tmp_path)
    p.mkdir()
    for name in ("meta.json", "human.csv", "robot.csv"):
        (p / name).write_text((src / name).read_text())
    f = p / HUMAN_FILE
    good = f.read_text().splitlines()[line - 1]
    garbage = text.replace("\n", " ").replace("\r", " ")
    if garbage.strip() == good or "\x0b" in garbage or "\x0c" in garbage or "\x1c" in garbage:
        return  # splitlines() would split there: not one line any more
    if any(ch in garbage for ch in "\x1d\x1e\x85\u2028\u2029"):
        return
    _replace_line(f, line, garbage)
    with pytest.raises(ConfigError, match=re.escape(f"{f}:{line}")):
        read_demo(p)


def test_structural_errors(tmp_path: Path) -> None:
    p = _small(tmp_path)
    f = p / HUMAN_FILE
    lines = f.read_text().splitlines()
    _replace_line(f, 1, lines[0].replace("seq_n", "seq"))
    with pytest.raises(ConfigError, match=r"human.csv:1.*'seq_n'"):
        read_demo(p)
    f.write_text("\n".join([lines[0], lines[2], lines[1], lines[3]]) + "\n")
    with pytest.raises(ConfigError, match=r"human.csv:3: t_s: time must increase"):
        read_demo(p)
    f.write_text("\n".join([*lines[:2], lines[2] + ",1"]) + "\n")
    with pytest.raises(ConfigError, match=r"human.csv:3: 34 fields, the header has 33"):
        read_demo(p)
    f.write_text("\n".join(lines) + "\n")
    (p / "robot.csv").unlink()
    with pytest.raises(ConfigError, match=r"robot.csv: missing"):
        read_demo(p)


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda m: m.update(version=2), "format/version"),
        (lambda m: m.update(gesture="Wave!"), "gesture"),
        (lambda m: m.update(human_rate_hz=-1), "human_rate_hz"),
        (lambda m: m.update(clock="wall"), "clock"),
        (lambda m: m.pop("calibration"), "calibration"),
    ],
)
def test_bad_meta(tmp_path: Path, edit, match: str) -> None:
    p = _small(tmp_path)
    meta = json.loads((p / META_FILE).read_text())
    edit(meta)
    (p / META_FILE).write_text(json.dumps(meta))
    with pytest.raises(ConfigError, match=match):
        read_demo(p)
    (p / META_FILE).write_text("{not json")
    with pytest.raises(ConfigError, match=r"meta.json: not JSON"):
        read_demo(p)


def test_labels(tmp_path: Path) -> None:
    p = _small(tmp_path)
    labels = span_labels(3, "grab", 1, 1)
    assert labels == ("stand", "grab", "stand")
    write_labels(p, labels)
    assert read_labels(p) == labels
    assert read_demo(p).labels == labels
    write_labels(p, labels[:2])
    with pytest.raises(ConfigError, match="2 labels for 3 rows"):
        read_demo(p)
    (p / "labels.csv").write_text("row_n,label\n0,stand\n2,grab\n")
    with pytest.raises(ConfigError, match=r"labels.csv:3: row_n: must be 1"):
        read_labels(p)
    (p / "labels.csv").write_text("row_n,label\n0,Stand\n")
    with pytest.raises(ConfigError, match=r"labels.csv:2: label"):
        read_labels(p)
    with pytest.raises(ConfigError, match="start <= end"):
        span_labels(3, "grab", 2, 1)
    with pytest.raises(ConfigError, match="start <= end"):
        span_labels(3, "grab", 0, 3)


def test_read_demos_takes_folders_of_demos_sorted(tmp_path: Path) -> None:
    a = _small(tmp_path / "set")
    (tmp_path / "set" / "demo").rename(tmp_path / "set" / "b")
    _small(tmp_path / "set")
    (tmp_path / "set" / "demo").rename(tmp_path / "set" / "a")
    got = read_demos([tmp_path / "set", tmp_path / "set" / "a"])
    assert [d.path.name for d in got if d.path] == ["a", "b", "a"]
    del a
    with pytest.raises(ConfigError, match="no such folder"):
        read_demos([tmp_path / "nope"])
    (tmp_path / "empty").mkdir()
    with pytest.raises(ConfigError, match="neither a demonstration"):
        read_demos([tmp_path / "empty"])
