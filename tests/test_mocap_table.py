"""The table frame: marker order, invariance under rigid motions, degenerate markers, TOML."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hrc.mocap.table import TableFrame, thesis_origin

# A 1200 x 800 mm table, corners counter-clockwise from above, 750 mm up.
CORNERS = np.array(
    [[-600.0, -400.0, 750.0], [600.0, -400.0, 750.0], [600.0, 400.0, 750.0], [-600.0, 400.0, 750.0]]
)
HAND = np.array([[10.0, -200.0, 790.0], [-150.0, 50.0, 900.0], [300.0, 300.0, 760.0]])


def _rotation(q: tuple[float, float, float, float]) -> np.ndarray:
    w, x, y, z = np.array(q) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _yaw(deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_axis_aligned_table() -> None:
    frame = TableFrame.from_markers(*CORNERS)
    np.testing.assert_allclose(frame.origin, [0.0, 0.0, 750.0])
    np.testing.assert_allclose(frame.matrix, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(frame.to_table(CORNERS[1]), [600.0, -400.0, 0.0], atol=1e-9)


def test_clockwise_numbering_keeps_z_up() -> None:
    """Numbered clockwise, x still runs table1->table2, z still up, y = z x x."""
    cw = CORNERS[[3, 2, 1, 0]]  # table1 at (-600, 400): x along +x, markers 3/4 at -y
    frame = TableFrame.from_markers(*cw)
    np.testing.assert_allclose(frame.matrix, np.eye(3), atol=1e-12)
    assert frame.to_table(cw[2])[1] < 0


def test_x_is_the_mean_of_the_parallel_edges() -> None:
    # A trapezoid-ish quadrilateral: edge 1->2 turned +4 deg, edge 4->3 turned -4 deg.
    c = CORNERS.copy()
    c[1, :2] = [-600 + 1200 * math.cos(math.radians(4)), -400 + 1200 * math.sin(math.radians(4))]
    c[2, :2] = [-600 + 1200 * math.cos(math.radians(4)), 400 - 1200 * math.sin(math.radians(4))]
    frame = TableFrame.from_markers(*c)
    np.testing.assert_allclose(frame.matrix[0], [1.0, 0.0, 0.0], atol=1e-12)


rigid = st.tuples(
    st.tuples(*[st.floats(-1.0, 1.0)] * 4).filter(lambda q: np.linalg.norm(q) > 0.1),
    st.tuples(*[st.floats(-5000.0, 5000.0)] * 3),
)


@given(rigid)
def test_rigid_motion_invariance(motion: tuple[tuple[float, ...], tuple[float, ...]]) -> None:
    """Moving the table, hand and up axis together leaves table coordinates unchanged."""
    q, t = motion
    rot, shift = _rotation(q), np.array(t)  # type: ignore[arg-type]
    before = TableFrame.from_markers(*CORNERS).to_table(HAND)
    moved = TableFrame.from_markers(*(CORNERS @ rot.T + shift), up=rot @ [0.0, 0.0, 1.0])
    np.testing.assert_allclose(moved.to_table(HAND @ rot.T + shift), before, atol=1e-6)
    np.testing.assert_allclose(moved.matrix @ moved.matrix.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(moved.matrix) > 0


@given(st.floats(-180.0, 180.0), st.tuples(*[st.floats(-3000.0, 3000.0)] * 3))
def test_turned_table_same_coordinates_thesis_not(yaw: float, t: tuple[float, ...]) -> None:
    """A table turned about the vertical: ours agrees; the thesis' origin-only map does not."""
    rot, shift = _yaw(yaw), np.array(t)
    before = TableFrame.from_markers(*CORNERS).to_table(HAND)
    moved_c, moved_h = CORNERS @ rot.T + shift, HAND @ rot.T + shift
    np.testing.assert_allclose(
        TableFrame.from_markers(*moved_c).to_table(moved_h), before, atol=1e-6
    )
    thesis_before = HAND - thesis_origin(*CORNERS)
    thesis_after = moved_h - thesis_origin(*moved_c)
    if abs(yaw) > 5:
        assert np.abs(thesis_after - thesis_before).max() > 10.0


def test_thesis_origin_defect() -> None:
    """x and y come from markers 1 and 4 (one short edge), not the table centre."""
    np.testing.assert_allclose(thesis_origin(*CORNERS), [-600.0, 0.0, 750.0])


@pytest.mark.parametrize(
    ("corners", "words"),
    [
        ([CORNERS[0], CORNERS[1], CORNERS[2], [np.nan, 0.0, 0.0]], "table4 is not finite"),
        ([CORNERS[0], CORNERS[0] + 1, CORNERS[2], CORNERS[3]], "table1 and table2 coincide"),
        ([[0, 0, 0], [100, 0, 0], [300, 0, 0], [600, 0, 0]], "collinear"),
        ([CORNERS[0], CORNERS[2], CORNERS[1], CORNERS[3]], "not in order"),
        ([[0, 0, 0], [1000, 0, 0], [1000, 0, 500], [0, 0, 500]], "from the up axis"),
    ],
)
def test_degenerate_markers(corners: list[object], words: str) -> None:
    with pytest.raises(ValueError, match=words):
        TableFrame.from_markers(*corners)  # type: ignore[arg-type]


def test_up_axis_configurable() -> None:
    """A Y-up mocap world: the same table stood in the xz plane, up=(0, 1, 0)."""
    to_y_up = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
    frame = TableFrame.from_markers(*(CORNERS @ to_y_up.T), up=(0.0, 1.0, 0.0))
    np.testing.assert_allclose(
        frame.to_table(HAND @ to_y_up.T), TableFrame.from_markers(*CORNERS).to_table(HAND)
    )


def test_toml_round_trip() -> None:
    frame = TableFrame.from_markers(*(CORNERS @ _yaw(33).T + [1500.0, 400.0, 0.0]))
    parsed = tomllib.loads(frame.to_toml())
    assert parsed["table"] == frame.to_toml_dict()
    back = TableFrame.from_dict(parsed["table"])
    assert back == frame
    np.testing.assert_array_equal(back.to_table(HAND), frame.to_table(HAND))


@pytest.mark.parametrize(
    ("d", "words"),
    [
        ({"rotation": np.eye(3).tolist()}, "origin_mm is required"),
        ({"origin_mm": [0, 0, 0]}, "rotation is required"),
        ({"origin_mm": [0, 0], "rotation": np.eye(3).tolist()}, "origin_mm must be 3 numbers"),
        ({"origin_mm": [0, 0, "1"], "rotation": np.eye(3).tolist()}, "origin_mm"),
        ({"origin_mm": [0, 0, 0], "rotation": [[1, 0, 0], [0, 1, 0]]}, "rotation must be 3 rows"),
        ({"origin_mm": [0, 0, 0], "rotation": [[1, 0, 0], [0, 1, 0], [0, 0, 2]]}, "orthonormal"),
        ({"origin_mm": [0, 0, 0], "rotation": [[1, 0, 0], [0, 1, 0], [0, 0, -1]]}, "reflection"),
        ({"origin_mm": [0, 0, 0], "rotation": np.eye(3).tolist(), "scale": 1}, "unknown keys"),
    ],
)
def test_from_dict_rejects(d: dict[str, object], words: str) -> None:
    with pytest.raises(ValueError, match=words):
        TableFrame.from_dict(d)


def test_to_world_inverts_to_table() -> None:
    frame = TableFrame.from_markers(*(CORNERS @ _yaw(-70).T + [10.0, 20.0, 30.0]))
    np.testing.assert_allclose(frame.to_world(frame.to_table(HAND)), HAND, atol=1e-9)
    assert TableFrame.identity().to_table(HAND).tolist() == HAND.tolist()
