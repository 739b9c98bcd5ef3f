"""The GEP action planner: Algorithm S1 choices, the livelock guard, explicit ends."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hrc.errors import ConfigError
from hrc.gep import parse_grammar
from hrc.gep.earley import Column
from hrc.plan.build import HANDOVER_GRAMMAR
from hrc.plan.haptic_model import UniformModel
from hrc.plan.haptic_spec import END
from hrc.plan.planner import (
    REASON_BUDGET,
    REASON_GOAL,
    Planner,
    seed_prefix_search,
)

HANDOVER = parse_grammar(HANDOVER_GRAMMAR)
STATE = np.zeros(14)


class Scripted:
    """An action model that returns a fixed table: previous action -> probabilities."""

    def __init__(self, actions: Sequence[str], table: dict[str | None, Sequence[float]]) -> None:
        self.actions = tuple(actions)
        self.table = table
        self.calls: list[str | None] = []

    @property
    def outputs(self) -> tuple[str, ...]:
        return (*self.actions, END)

    def predict(self, state: npt.ArrayLike, previous: str | None) -> npt.NDArray[np.float64]:
        self.calls.append(previous)
        return np.asarray(self.table.get(previous, self.table[None]), dtype=np.float64)


def plan(planner: Planner) -> list[str]:
    while not planner.done:
        planner.next_action(STATE)
    return list(planner.prefix)


def test_uniform_model_follows_the_grammar_alone() -> None:
    p = Planner(HANDOVER, UniformModel(HANDOVER.classes))
    assert plan(p) == ["grab", "lift", "move", "place"]
    steps = p.steps
    assert steps[1].grammar_prob == pytest.approx(0.8)
    assert [(c.action, c.why) for c in steps[1].alternatives] == [("grab", "lower score")]
    assert steps[-1].end and steps[-1].reason == REASON_GOAL and steps[-1].complete


def test_the_seed_search_livelocks_where_the_planner_moves_on() -> None:
    uniform = np.full(4, 0.25)
    # the seed's prefix search explains the new row as "grab going on": no new action,
    # and with the same model the next step is the same question again
    assert seed_prefix_search(HANDOVER, ["grab"], uniform) == ("grab",)
    # a confident model gets past it in the seed too
    assert seed_prefix_search(HANDOVER, ["grab"], [0.02, 0.9, 0.05, 0.03]) == ("grab", "lift")
    p = Planner(HANDOVER, UniformModel(HANDOVER.classes))
    p.next_action(STATE)
    assert p.next_action(STATE).action == "lift"


def test_model_evidence_overrides_the_grammar_prior() -> None:
    # after grab the model says "grab again" (a missed grasp): 0.2 x 0.9 > 0.8 x 0.05
    m = Scripted(HANDOVER.classes, {None: [0.05, 0.8, 0.05, 0.05, 0.05],
                                    "grab": [0.9, 0.05, 0.02, 0.02, 0.01]})
    p = Planner(HANDOVER, m)
    p.next_action(STATE)
    s = p.next_action(STATE)
    assert s.action == "grab"
    assert s.score == pytest.approx(0.2 * 0.9 / (0.2 * 0.9 + 0.8 * 0.05))
    assert m.calls == ["grab"]  # step 0 is uniform (Algorithm S1 line 5): no call


def test_repeat_cap_stops_a_confident_model() -> None:
    always_grab = Scripted(HANDOVER.classes, {None: [0.97, 0.01, 0.01, 0.005, 0.005]})
    p = Planner(HANDOVER, always_grab, max_repeats=3)
    got = plan(p)
    assert got == ["grab", "grab", "grab", "lift", "move", "place"]
    capped = p.steps[3]
    assert capped.action == "lift"
    assert any(c.why.startswith("repeat cap") and c.action == "grab" for c in capped.alternatives)


def test_a_repeat_the_grammar_requires_is_not_capped() -> None:
    g = parse_grammar("S -> 'a' 'a' 'a' 'a' 'b' [1.0]")
    p = Planner(g, UniformModel(g.classes), max_repeats=1)
    assert plan(p) == ["a", "a", "a", "a", "b"]


def test_step_budget_ends_an_endless_grammar() -> None:
    g = parse_grammar("S -> S 'a' [0.5] | 'a' [0.5]")
    never_end = Scripted(g.classes, {None: [1.0, 0.0]})
    p = Planner(g, never_end, max_steps=5, max_repeats=100)
    assert plan(p) == ["a"] * 5
    last = p.steps[-1]
    assert last.end and last.reason == REASON_BUDGET and last.complete


def test_the_end_is_a_choice_the_model_takes_part_in() -> None:
    g = parse_grammar("S -> 'a' [0.5] | 'a' 'b' [0.5]")
    wants_b = Scripted(g.classes, {None: [0.1, 0.8, 0.1]})
    assert plan(Planner(g, wants_b)) == ["a", "b"]
    wants_end = Scripted(g.classes, {None: [0.1, 0.1, 0.8]})
    p = Planner(g, wants_end)
    assert plan(p) == ["a"]
    assert p.steps[-1].reason == REASON_GOAL
    assert [c.action for c in p.steps[-1].alternatives] == ["b"]


def test_a_model_that_rules_out_everything_leaves_the_grammar_to_decide() -> None:
    zero = Scripted(HANDOVER.classes, {None: [0.0] * 5})
    p = Planner(HANDOVER, zero)
    assert plan(p) == ["grab", "lift", "move", "place"]
    assert "grammar alone" in p.steps[1].model


def test_done_planner_repeats_its_end_and_reset_starts_over() -> None:
    p = Planner(HANDOVER, UniformModel(HANDOVER.classes))
    plan(p)
    last = p.steps[-1]
    assert p.next_action(STATE) is last
    p.reset()
    assert p.prefix == () and not p.done
    assert p.next_action(STATE).action == "grab"


def test_bad_models_and_settings_are_config_errors() -> None:
    with pytest.raises(ConfigError, match="no output"):
        Planner(HANDOVER, UniformModel(("grab", "lift")))
    with pytest.raises(ConfigError):
        Planner(HANDOVER, UniformModel(HANDOVER.classes), max_steps=0)
    bad = Scripted(HANDOVER.classes, {None: [np.nan, 0, 0, 0, 0]})
    p = Planner(HANDOVER, bad)
    p.next_action(STATE)
    with pytest.raises(ConfigError, match="probabilities"):
        p.next_action(STATE)


def test_step_records_serialise() -> None:
    p = Planner(HANDOVER, UniformModel(HANDOVER.classes))
    plan(p)
    js = [s.to_json() for s in p.steps]
    assert js[1]["action"] == "lift" and js[1]["alternatives"][0]["action"] == "grab"
    assert js[-1]["action"] is None and js[-1]["end"] is True


GRAMMARS = [
    HANDOVER_GRAMMAR,
    "S -> S 'a' 'b' [0.6] | 'c' [0.4]",
    "S -> 'a' S 'b' [0.3] | 'a' 'b' [0.7]",
    "S -> A B [0.5] | B [0.5]\nA -> 'a' [0.5] | 'a' A [0.5]\nB -> 'b' [1.0]",
]


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(GRAMMARS), st.data())
def test_any_model_gives_a_grammatical_prefix_within_the_budget(text: str, data: st.DataObject
                                                                ) -> None:
    g = parse_grammar(text)
    n = g.n_classes + 1
    rows = data.draw(st.lists(st.lists(st.floats(0, 1), min_size=n, max_size=n),
                              min_size=1, max_size=6))

    class Random:
        outputs = (*g.classes, END)
        i = 0

        def predict(self, state: object, previous: str | None) -> npt.NDArray[np.float64]:
            self.i += 1
            return np.asarray(rows[self.i % len(rows)])

    p = Planner(g, Random(), max_steps=12, max_repeats=2)
    got = plan(p)
    assert len(got) <= 12
    col = Column.root(g)
    for a in got:
        nxt = col.scan(g.class_index(a))
        assert nxt is not None
        col = nxt
    assert p.steps[-1].complete == col.complete
    if p.steps[-1].reason == REASON_GOAL:
        assert col.complete
