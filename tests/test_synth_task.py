"""Synthetic hand-over demonstrations and the actions.csv format."""

from __future__ import annotations

import contextlib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hrc.demos.actions import (
    HEADER,
    N_ROBOT_HAPTIC,
    ActionRecord,
    check_actions,
    human_postcondition,
    parse_actions,
    read_actions,
    write_actions,
)
from hrc.demos.format import read_demo
from hrc.demos.synth_task import TaskSynthOptions, synth_task_demo, synth_task_demos
from hrc.errors import ConfigError
from hrc.gep import parse_grammar
from hrc.gep.earley import grammar_prefix_log_prob
from hrc.plan.build import HANDOVER_GRAMMAR


def test_deterministic_by_seed_and_index() -> None:
    a, b = synth_task_demo(3, 7), synth_task_demo(3, 7)
    assert np.array_equal(a.demo.human, b.demo.human)
    assert np.array_equal(a.demo.robot_q, b.demo.robot_q)
    assert a.sentence == b.sentence
    c = synth_task_demo(4, 7)
    assert not np.array_equal(a.demo.robot_q[:10], c.demo.robot_q[:10])


def test_every_demo_is_a_sentence_of_the_handover_grammar() -> None:
    g = parse_grammar(HANDOVER_GRAMMAR)
    sentences = set()
    for i in range(12):
        td = synth_task_demo(i, 1, TaskSynthOptions(miss_rate=0.4))
        col = [g.class_index(a) for a in td.sentence]
        assert grammar_prefix_log_prob(g, tuple(col)) > -np.inf
        assert td.sentence[-3:] == ("lift", "move", "place")
        sentences.add(td.sentence)
        check_actions(td.demo, td.actions)
    assert ("grab", "grab", "lift", "move", "place") in sentences  # misses happen


def test_post_conditions_tell_a_missed_grasp_from_a_held_object() -> None:
    held, missed = [], []
    for i in range(15):
        td = synth_task_demo(i, 2, TaskSynthOptions(miss_rate=0.5))
        for k, a in enumerate(td.actions):
            if a.label != "grab":
                continue
            again = k + 1 < len(td.actions) and td.actions[k + 1].label == "grab"
            post = human_postcondition(td.demo, a.end_row)
            (missed if again else held).append((post[:5].mean(), a.robot[13]))
    assert held and missed
    assert min(p for p, _ in held) > 150 > max(p for p, _ in missed)  # glove pressure
    assert min(c for _, c in held) > 0.2 > max(c for _, c in missed)  # gripper current


def test_written_demos_read_back_and_keep_their_actions(tmp_path: Path) -> None:
    paths = synth_task_demos(tmp_path, 2, 5)
    for i, p in enumerate(paths):
        demo = read_demo(p)
        acts = read_actions(p)
        td = synth_task_demo(i, 5)
        assert demo.labels == td.demo.labels
        assert len(acts) == len(td.actions)
        for a, b in zip(acts, td.actions, strict=True):
            assert (a.label, a.start_row, a.end_row, a.t_end_s) == (
                b.label, b.start_row, b.end_row, b.t_end_s)
            assert np.array_equal(a.robot, b.robot)  # repr: bit-exact
        check_actions(demo, acts)


def test_bad_counts_and_options() -> None:
    with pytest.raises(ConfigError):
        synth_task_demos(Path("/nonexistent"), 0, 1)
    with pytest.raises(ConfigError, match="miss_rate"):
        TaskSynthOptions(miss_rate=1.0)
    with pytest.raises(ConfigError):
        synth_task_demo(-1, 1)


def _text() -> str:
    td = synth_task_demo(1, 3)
    p = Path("/tmp/hrc-test-actions.csv")
    write_actions(p, td.actions)
    text = p.read_text(encoding="utf-8")
    p.unlink()
    return text


TEXT = _text()


def test_parse_whole() -> None:
    acts = parse_actions(TEXT)
    assert [a.label for a in acts][-3:] == ["lift", "move", "place"]


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda t: t.replace("action_n", "n", 1), "header"),
        (lambda t: t.replace("\n1,", "\n7,", 1), "action_n"),
        (lambda t: t.replace(",lift,", ",Lift,", 1), "label"),
        (lambda t: t + "9,x\n", "fields"),
        (lambda t: "", "header"),
    ],
)
def test_parse_errors_name_the_problem(edit: object, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        parse_actions(edit(TEXT))  # type: ignore[operator]


def test_check_actions_catches_a_mismatch() -> None:
    td = synth_task_demo(0, 3)
    bad = [ActionRecord("place", td.actions[0].start_row, td.actions[0].end_row, 1.0,
                        np.zeros(N_ROBOT_HAPTIC))]
    with pytest.raises(ConfigError, match="disagrees"):
        check_actions(td.demo, bad)
    far = [ActionRecord("grab", 0, len(td.demo.human_t_s), 1.0, np.zeros(N_ROBOT_HAPTIC))]
    with pytest.raises(ConfigError, match="ends at row"):
        check_actions(td.demo, far)


@settings(max_examples=150, deadline=None)
@given(st.integers(0, len(TEXT)))
def test_truncated_is_an_error_or_a_prefix_of_the_actions(cut: int) -> None:
    whole = parse_actions(TEXT)
    try:
        got = parse_actions(TEXT[:cut])
    except ConfigError:
        return
    assert len(got) <= len(whole)
    for a, b in zip(got, whole, strict=False):
        assert a.label == b.label


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=300))
def test_garbage_is_a_config_error_never_a_crash(junk: str) -> None:
    for text in (junk, ",".join(HEADER) + "\n" + junk):
        with contextlib.suppress(ConfigError):
            parse_actions(text)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(0, len(TEXT) - 1), min_size=1, max_size=4), st.characters())
def test_corrupted_bytes(positions: list[int], ch: str) -> None:
    b = list(TEXT)
    for p in positions:
        b[p] = ch
    with contextlib.suppress(ConfigError):
        parse_actions("".join(b))
