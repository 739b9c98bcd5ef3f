"""Pressure scripts: generators, the text format and decoding captures back into scripts."""

from __future__ import annotations

import itertools
import textwrap
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import hrc.glove.script as script_mod
from hrc.capture import LINKTYPE_USER0, LINKTYPE_USER1, CaptureRecord, PcapngWriter, PcapWriter
from hrc.glove.link_model import simulate_link
from hrc.glove.script import (
    dump_script,
    from_capture,
    grab_release,
    load_script,
    parse_script,
    ramp,
    random_walk,
    static,
    sweep_all_values,
)

EPOCH_NS = 1_700_000_000_000_000_000


def longest_run(values: list[int], value: int) -> int:
    best = run = 0
    for v in values:
        run = run + 1 if v == value else 0
        best = max(best, run)
    return best


# -- generators ---------------------------------------------------------------


def test_static_and_ramp() -> None:
    assert static((1, 2, 3, 4, 5), 3) == [(1, 2, 3, 4, 5)] * 3
    r = ramp((0, 0, 0, 0, 255), (255, 100, 0, 10, 0), 6)
    assert r[0] == (0, 0, 0, 0, 255)
    assert r[-1] == (255, 100, 0, 10, 0)
    assert all(a[0] <= b[0] and a[4] >= b[4] for a, b in itertools.pairwise(r))
    assert ramp((1, 1, 1, 1, 1), (9, 9, 9, 9, 9), 1) == [(1, 1, 1, 1, 1)]
    with pytest.raises(ValueError, match=r"0\.\.255"):
        static((1, 2, 3, 4, 256), 1)
    with pytest.raises(ValueError, match="5 integer"):
        ramp((1, 2, 3), (1, 2, 3), 2)


@pytest.mark.parametrize("n", [1, 2])
def test_sweep_covers_every_value_on_every_finger(n: int) -> None:
    sweep = sweep_all_values(n)
    assert len(sweep) == 256 * n
    for f in range(5):
        assert {p[f] for p in sweep} == set(range(256))
    assert sweep[:n] == [sweep[0]] * n


def test_grab_release_is_deterministic_and_realistic() -> None:
    a = grab_release(3000, seed=7)
    assert a == grab_release(3000, seed=7)
    assert a != grab_release(3000, seed=8)
    assert len(a) == 3000
    assert all(0 <= v <= 255 for p in a for v in p)
    # Strong grasps saturate: long holds of exactly 255 on some finger.
    assert max(longest_run([p[f] for p in a], 255) for f in range(5)) >= 10
    # Smooth: no finger jumps across most of the range in one message.
    steps = [abs(x[f] - y[f]) for x, y in itertools.pairwise(a) for f in range(5)]
    assert max(steps) < 150
    # At rest the sensors read a low baseline with a little noise.
    assert min(max(p) for p in a) < 25
    # Seeds are people: their mean pressure differs.
    means = [sum(map(sum, grab_release(3000, seed=s))) / 3000 for s in range(6)]
    assert max(means) - min(means) > 20


def test_random_walk() -> None:
    w = random_walk(500, seed=1, p255=0.0, step=4)
    assert w == random_walk(500, seed=1, p255=0.0, step=4)
    assert all(abs(x[f] - y[f]) <= 4 for x, y in itertools.pairwise(w) for f in range(5))
    assert random_walk(10, seed=1, p255=1.0) == [(255,) * 5] * 10
    jumpy = random_walk(2000, seed=2, p255=0.05)
    share = sum(v == 255 for p in jumpy for v in p) / (5 * 2000)
    assert share >= 0.04
    with pytest.raises(ValueError, match="p255"):
        random_walk(1, p255=1.5)


# -- text scripts -------------------------------------------------------------


def docstring_example() -> str:
    doc = script_mod.__doc__
    assert doc is not None
    block = doc.split("::\n", 1)[1].split("\n\n", 1)[0]
    return textwrap.dedent(block)


def test_docstring_example_parses_as_documented() -> None:
    period_s = 0.05
    s = parse_script(docstring_example(), period_s=period_s)
    grasp = (255, 255, 180, 90, 40)
    rest = (12, 10, 8, 9, 11)
    # Ends at 1900 ms: 39 messages at 50 ms.
    assert len(s) == 39
    # Each repetition: rest 0..149 ms, grasp 150..599 ms.
    for r in range(3):
        base = r * 12
        assert s[base : base + 3] == [rest] * 3
        assert s[base + 3 : base + 12] == [grasp] * 9
    # The last repetition's closing line holds until the line at 1900 ms.
    assert s[36:38] == [rest] * 2
    assert s[38] == (0, 0, 0, 0, 0)


def test_lines_at_the_period_are_one_message_each() -> None:
    text = "0 1 1 1 1 1\n11.5 2 2 2 2 2\n23 3 3 3 3 3\n"
    assert parse_script(text) == [(1,) * 5, (2,) * 5, (3,) * 5]
    # Sample-and-hold: a slow script holds, a fast one is sampled.
    assert parse_script("0 1 1 1 1 1\n30 2 2 2 2 2\n") == [(1,) * 5] * 3 + [(2,) * 5]
    assert parse_script("0 1 1 1 1 1\n1 2 2 2 2 2\n2 3 3 3 3 3\n") == [(1,) * 5, (3,) * 5]
    # Before the first line the first line's values hold.
    assert parse_script("20 4 4 4 4 4\n") == [(4,) * 5] * 3


def test_nested_repeats() -> None:
    text = """
    repeat 2
      repeat 2
        0 1 1 1 1 1
        11.5 2 2 2 2 2
        23 2 2 2 2 2
      end
      46 9 9 9 9 9
      69 9 9 9 9 9
    end
    """
    one, two, nine = (1,) * 5, (2,) * 5, (9,) * 5
    # Inner: 23 ms; twice = 46 ms, then 23 ms of nines: 69 ms per outer repetition.
    outer = [one, two, one, two, nine, nine]
    assert parse_script(text) == outer * 2 + [nine]


@pytest.mark.parametrize(
    ("text", "line", "why"),
    [
        ("0 1 2 3 4\n", 1, "t_ms p1"),
        ("0 1 2 3 4 5\n10 1 2 3 4 x\n", 2, "integers"),
        ("0 1 2 3 4 256\n", 1, "0..255"),
        ("zero 1 2 3 4 5\n", 1, "not a number"),
        ("-1 1 2 3 4 5\n", 1, ">= 0"),
        ("nan 1 2 3 4 5\n", 1, "finite"),
        ("10 1 2 3 4 5\n5 1 2 3 4 5\n", 2, "before the end"),
        ("# c\nrepeat\n0 1 1 1 1 1\nend\n", 2, "repeat N"),
        ("repeat 0\n0 1 1 1 1 1\nend\n", 1, "N >= 1"),
        ("0 1 1 1 1 1\nend\n", 2, "without 'repeat'"),
        ("0 1 1 1 1 1\nrepeat 2\n0 1 1 1 1 1\n", 2, "without 'end'"),
        ("repeat 2\nend\n", 1, "empty"),
        ("repeat 2\n0 1 1 1 1 1\nend\n", 1, "more than 0 ms"),
        ("repeat 2\n0 1 1 1 1 1\n10 1 1 1 1 1\nend extra\n", 4, "takes nothing"),
        ("0 1 1 1 1 1\nrepeat 2\n0 1 1 1 1 1\n10 2 2 2 2 2\nend\n15 1 1 1 1 1\n", 6, "before"),
    ],
)
def test_errors_name_the_line(text: str, line: int, why: str) -> None:
    with pytest.raises(ValueError, match=rf"^demo.txt:{line}: .*{why}"):
        parse_script(text, source="demo.txt")


def test_empty_script_is_an_error(tmp_path: Path) -> None:
    path = tmp_path / "empty.txt"
    path.write_text("# nothing\n\n")
    with pytest.raises(ValueError, match=r"empty\.txt: the script has no lines"):
        load_script(path)


def test_load_script_names_the_file(tmp_path: Path) -> None:
    path = tmp_path / "grasp.txt"
    path.write_text("0 1 2 3 4 5\n11.5 1 2 3 4\n")
    with pytest.raises(ValueError, match=r"grasp\.txt:2: "):
        load_script(path)
    path.write_text(docstring_example())
    assert load_script(path, period_s=0.05) == parse_script(docstring_example(), period_s=0.05)


pressures_st = st.tuples(*[st.integers(0, 255)] * 5)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(pressures_st, min_size=1, max_size=60),
    st.sampled_from([0.0115, 0.01, 0.0123456, 0.1]),
)
def test_dump_parse_round_trip(
    messages: list[tuple[int, int, int, int, int]], period_s: float
) -> None:
    assert parse_script(dump_script(messages, period_s=period_s), period_s=period_s) == messages


# -- captures -----------------------------------------------------------------


def test_from_capture_decodes_a_recorded_link(tmp_path: Path) -> None:
    sent = random_walk(200, seed=4, p255=0.05)
    link = simulate_link(sent, seed=5)
    path = tmp_path / "glove.pcap"
    with PcapWriter(path, LINKTYPE_USER0) as w:
        for t, data in link.reads:
            w.write((EPOCH_NS + round(t * 1e9), data))
    assert from_capture(path) == sent


def test_from_capture_skips_other_link_types(tmp_path: Path) -> None:
    sent = grab_release(100, seed=1)
    link = simulate_link(sent, seed=2)
    path = tmp_path / "mixed.pcapng"
    with PcapngWriter(path, (LINKTYPE_USER0, LINKTYPE_USER1)) as w:
        for t, data in link.reads:
            t_ns = EPOCH_NS + round(t * 1e9)
            w.write((t_ns, data))
            w.write(CaptureRecord(t_ns, LINKTYPE_USER1, b"\xff" * 12))
    assert from_capture(path) == sent


def test_from_capture_on_the_shared_sample(samples_dir: Path) -> None:
    pressures = from_capture(samples_dir / "glove-clean.pcap")
    assert len(pressures) > 580
    assert all(len(p) == 5 and all(0 <= v <= 255 for v in p) for p in pressures)
