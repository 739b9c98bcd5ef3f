"""The command recording: CSV and .npz round trips, headers, bad files."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hrc.errors import DecodeError
from hrc.xarm.controller import CommandRecord
from hrc.xarm.record import (
    CSV_HEADER,
    read_records,
    records_from_csv,
    records_to_csv,
    write_records,
)

anyfloat = st.floats(allow_nan=True, allow_infinity=True)
names = st.text(st.characters(codec="utf-8", exclude_categories=("Cs", "Cc")), max_size=12)


@st.composite
def command_records(draw: st.DrawFn) -> CommandRecord:
    servo = draw(st.booleans())
    values = (
        tuple(draw(st.lists(anyfloat, min_size=10, max_size=10)))
        if servo
        else tuple(draw(st.lists(anyfloat, max_size=6)))
    )
    return CommandRecord(
        t_ns=draw(st.integers(0, 2**63 - 1)),
        trans_id=draw(st.integers(0, 0xFFFF)),
        code=29 if servo else draw(st.integers(0, 255).filter(lambda c: c != 29)),
        name=draw(names),
        outcome=draw(names),
        values=values,
        implied_speed=draw(anyfloat),
    )


def same(a: CommandRecord, b: CommandRecord) -> bool:
    def eq(x: float, y: float) -> bool:
        return (math.isnan(x) and math.isnan(y)) or x == y

    return (
        (a.t_ns, a.trans_id, a.code, a.name, a.outcome)
        == (b.t_ns, b.trans_id, b.code, b.name, b.outcome)
        and len(a.values) == len(b.values)
        and all(eq(x, y) for x, y in zip(a.values, b.values, strict=True))
        and eq(a.implied_speed, b.implied_speed)
    )


@settings(suppress_health_check=[HealthCheck.function_scoped_fixture], max_examples=40)
@given(st.lists(command_records(), max_size=8), st.sampled_from([".csv", ".npz"]))
def test_roundtrip(tmp_path: Path, recs: list[CommandRecord], suffix: str) -> None:
    path = tmp_path / f"rec{suffix}"
    write_records(path, recs)
    back = read_records(path)
    assert len(back) == len(recs)
    assert all(same(a, b) for a, b in zip(recs, back, strict=True))


def test_csv_header_names_every_column_with_its_unit() -> None:
    text = records_to_csv([CommandRecord(5, 1, 29, "move_servoj", "ok", (0.1,) * 10, 0.5)])
    header = text.splitlines()[0].split(",")
    assert header == list(CSV_HEADER)
    assert all("[" in h and h.endswith("]") for h in header)
    assert "j1[rad]" in header
    assert "t_ns[ns]" in header


def test_csv_rejects_foreign_files() -> None:
    with pytest.raises(DecodeError) as e:
        records_from_csv("a,b,c\n1,2,3\n")
    assert e.value.reason == "bad_header"
    good = records_to_csv([CommandRecord(5, 1, 13, "get_state", "ok")])
    with pytest.raises(DecodeError) as e2:
        records_from_csv(good + "1,2\n")
    assert e2.value.reason == "bad_row"
    bad_value = good.splitlines()[1].replace("5", "x", 1)
    with pytest.raises(DecodeError):
        records_from_csv(good.splitlines()[0] + "\n" + bad_value + "\n")


def test_npz_rejects_foreign_files(tmp_path: Path) -> None:
    p = tmp_path / "x.npz"
    np.savez(p, t_ns=np.zeros(2))
    with pytest.raises(DecodeError):
        read_records(p)
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip")
    with pytest.raises(DecodeError):
        read_records(junk)


def test_unknown_suffix(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"\.csv or \.npz"):
        write_records(tmp_path / "r.txt", [])
    with pytest.raises(ValueError, match=r"\.csv or \.npz"):
        read_records(tmp_path / "r.json")
