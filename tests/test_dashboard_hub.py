"""hrc.dashboard.hub and hrc.dashboard.config: ring buffers against a list model,
cursored deltas, decimation, CSV export (round trip through the csv module), and
the [dashboard] keys."""

from __future__ import annotations

import csv
import io
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hrc.dashboard.config import DashboardConfig, enable_at, parse_bind
from hrc.dashboard.hub import Hub, Stream, decimate, format_csv
from hrc.errors import ConfigError


@given(st.integers(2, 20), st.lists(st.integers(1, 7), max_size=40))
def test_stream_keeps_the_newest_rows_in_order_through_wraps(cap: int, batches: list[int]) -> None:
    s = Stream("x", ("a", "b"), capacity=cap)
    model: list[tuple[float, float, float]] = []
    t = 0.0
    for n in batches:
        for _ in range(n):
            t += 1.0
            s.append(t, (t * 2, -t))
            model.append((t, t * 2, -t))
        kept = model[-cap:]
        assert s.rows(s.oldest).tolist() == [list(r) for r in kept]
        assert s.oldest == len(model) - len(kept)
        # Any sub-range by sequence number, clipped to what is kept.
        for start in (0, s.oldest, max(0, len(model) - 3)):
            want = model[max(start, s.oldest) :]
            assert s.rows(start).tolist() == [list(r) for r in want]
    if model:
        assert s.since(t - 2.5).tolist() == [list(r) for r in model[-cap:] if r[0] >= t - 2.5]


@given(st.lists(st.integers(0, 9), max_size=30), st.integers(50, 200))
def test_deltas_deliver_every_row_once_without_decimation(batches: list[int], budget: int) -> None:
    hub = Hub(history_s=100.0)
    s = hub.add_stream("p", ("v",), rate_hz=10.0)  # 1000 rows: never wraps here
    cursors = hub.cursors()
    got: list[float] = []
    t = 0
    for n in batches:
        for _ in range(n):
            t += 1
            s.append(float(t), (float(t),))
        rows, cursors = hub.delta(cursors, budget)
        got += [r[0] for r in rows.get("p", [])]  # type: ignore[misc]
    assert got == [float(i) for i in range(1, t + 1)]


@given(st.integers(1, 500), st.integers(1, 60))
def test_decimate_bounds_the_points_and_keeps_the_newest(n: int, budget: int) -> None:
    rows = np.arange(n, dtype=np.float64).reshape(-1, 1)
    d = decimate(rows, budget)
    assert len(d) == min(n, budget)
    assert d[-1, 0] == n - 1
    assert np.all(np.diff(d[:, 0]) > 0)  # in order, no duplicates


def test_delta_decimates_a_burst_and_moves_the_cursor_past_it() -> None:
    hub = Hub(history_s=100.0)
    s = hub.add_stream("p", ("v",), rate_hz=100.0)
    c = hub.cursors()
    for i in range(1000):
        s.append(float(i), (float(i),))
    rows, c = hub.delta(c, 10)
    assert len(rows["p"]) == 10 and rows["p"][-1] == [999.0, 999.0]
    assert hub.delta(c, 10)[0] == {}


def test_missing_values_are_null_in_json_and_empty_in_csv() -> None:
    hub = Hub(history_s=10.0)
    s = hub.add_stream("m", ("x", "y"), rate_hz=1.0)
    s.append(1700000000.25, (1.5, math.nan))
    rows, _ = hub.delta({}, 10)
    assert rows["m"] == [[1700000000.25, 1.5, None]]
    assert hub.csv("m", 60.0) == "t_unix_s,x,y\n1700000000.250000,1.5,\n"


@given(
    st.lists(
        st.tuples(st.integers(0, 255), st.floats(-1e6, 1e6, allow_nan=False, width=32)),
        min_size=1,
        max_size=50,
    )
)
def test_csv_round_trips_through_the_csv_module(rows: list[tuple[int, float]]) -> None:
    hub = Hub(history_s=100.0)
    s = hub.add_stream("r", ("count", "level"), rate_hz=10.0)
    t0 = 1_797_000_000.0
    for i, (a, b) in enumerate(rows):
        s.append(t0 + i * 0.0115, (a, b))
    text = hub.csv("r", 1e9)
    back = list(csv.DictReader(io.StringIO(text)))
    assert len(back) == len(rows)
    for i, (r, (a, b)) in enumerate(zip(back, rows, strict=True)):
        assert float(r["t_unix_s"]) == pytest.approx(t0 + i * 0.0115, abs=1e-6)
        assert int(r["count"]) == a
        assert float(r["level"]) == pytest.approx(b, rel=1e-8, abs=1e-30)


def test_csv_window_is_the_last_seconds_before_now() -> None:
    hub = Hub(history_s=100.0)
    s = hub.add_stream("w", ("v",), rate_hz=10.0)
    for i in range(100):
        s.append(1000.0 + i, (float(i),))
    rows = hub.window_rows("w", 10.0, now_s=1099.5)
    assert rows[:, 1].tolist() == [float(i) for i in range(90, 100)]
    assert format_csv(("v",), rows[:1]) == "t_unix_s,v\n1090.000000,90\n"
    with pytest.raises(KeyError):
        hub.window_rows("nope", 10.0)


def test_memory_is_fixed_by_history_and_rate() -> None:
    hub = Hub(history_s=60.0)
    s = hub.add_stream("p", ("a",), rate_hz=100.0)
    assert s.capacity == 6000
    for i in range(20_000):
        s.append(float(i), (1.0,))
    assert len(s.rows(0)) == 6000 and s.rows(0)[0, 0] == 14_000.0


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda h: h.add_stream("Bad Name", ("a",), rate_hz=1.0), "stream name"),
        (lambda h: h.add_stream("ok", (), rate_hz=1.0), "column"),
        (lambda h: h.add_stream("ok", ("a", "a"), rate_hz=1.0), "duplicate"),
        (lambda h: h.add_stream("ok", ("a",), rate_hz=0.0), "rate_hz"),
    ],
)
def test_bad_streams_are_refused(make: object, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        make(Hub())  # type: ignore[operator]


def test_events_are_bounded_and_cursored() -> None:
    hub = Hub()
    for i in range(600):
        hub.event(float(i), "explanation", {"n": i})
    assert hub.event_seq == 600
    assert len(hub.events_since(0)) == 500
    assert [e.data["n"] for e in hub.events_since(598)] == [598, 599]


# -- [dashboard] ---------------------------------------------------------------------


def test_parse_bind() -> None:
    assert parse_bind("127.0.0.1:8080") == ("127.0.0.1", 8080)
    assert parse_bind("[::1]:0") == ("::1", 0)
    for bad in ("localhost:80", "127.0.0.1", "127.0.0.1:70000", "1.2.3.4:x", ":80"):
        with pytest.raises(ValueError, match="bind"):
            parse_bind(bad)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"bind": "0.0.0.0"},
        {"display_hz": 0.0},
        {"display_hz": math.nan},
        {"points_hz": 5000.0},
        {"history_s": 5.0},
        {"history_s": 1e6},
    ],
)
def test_dashboard_config_validation(kwargs: dict[str, object]) -> None:
    with pytest.raises(ValueError):
        DashboardConfig(**kwargs)  # type: ignore[arg-type]


def test_enable_at_overrides_and_names_the_flag() -> None:
    cfg = enable_at(DashboardConfig(), "127.0.0.1:0")
    assert cfg.enabled and cfg.address() == ("127.0.0.1", 0)
    with pytest.raises(ConfigError, match="--dashboard"):
        enable_at(DashboardConfig(), "nowhere")
