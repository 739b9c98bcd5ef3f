"""PCFG text format: NLTK syntax, class mapping, closures, errors with line numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hrc.errors import ConfigError
from hrc.gep import builtin_grammar, load_grammar, parse_grammar
from hrc.gep.earley import Column, grammar_prefix_log_prob

ICML = "R -> R '+' R [0.4] | '0' [0.3] | '1' [0.3]"


def test_nltk_syntax_and_class_order() -> None:
    g = parse_grammar(ICML, classes=["0", "1", "+"])
    assert g.nonterminals == ("R",)
    assert g.classes == ("0", "1", "+")
    assert [r.prob for r in g.rules] == [0.4, 0.3, 0.3]
    assert g.rules[0].rhs[1].terminal and g.rules[0].rhs[1].index == 2
    assert g.repeat_free  # R '+' R: a digit and '+' alternate


def test_default_classes() -> None:
    assert parse_grammar("S -> '2' S [0.5] | '0' [0.5]").classes == ("0", "1", "2")
    g = parse_grammar('S -> "wave" A [1.0]\nA -> \'grab\' [1.0]  # comment')
    assert g.classes == ("wave", "grab")
    g = parse_grammar("%classes grab wave\nS -> 'wave' 'grab' [1.0]")
    assert g.classes == ("grab", "wave")


def test_hash_inside_quotes_is_a_terminal() -> None:
    g = parse_grammar("S -> '#' [1.0] # a comment")
    assert g.classes == ("#",)


def test_repeat_free() -> None:
    assert parse_grammar("S -> 'a' 'b' S [0.5] | 'a' [0.5]").repeat_free
    assert not parse_grammar("S -> 'a' S [0.5] | 'a' [0.5]").repeat_free
    assert not parse_grammar("S -> A A [1.0]\nA -> 'x' [1.0]").repeat_free
    assert parse_grammar(builtin_grammar("gestures")).repeat_free


def test_left_recursion_prefix_probabilities() -> None:
    # S -> S 'a' | 'b': sentences b a^n; every one starts with "b"
    g = parse_grammar("S -> S 'a' [0.5] | 'b' [0.5]")
    a, b = g.class_index("a"), g.class_index("b")
    assert math.isclose(math.exp(grammar_prefix_log_prob(g, (b,))), 1.0)
    assert math.isclose(math.exp(grammar_prefix_log_prob(g, (b, a, a))), 0.25)
    assert grammar_prefix_log_prob(g, (a,)) == -math.inf
    col = Column.root(g).scan(b)
    assert col is not None and col.complete
    assert math.isclose(math.exp(col.log_sentence), 0.5)


def test_unit_chain() -> None:
    g = parse_grammar("S -> A [1.0]\nA -> B [0.5] | 'x' [0.5]\nB -> 'y' [1.0]")
    col = Column.root(g).scan(g.class_index("y"))
    assert col is not None and math.isclose(math.exp(col.log_sentence), 0.5)


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("", "no productions"),
        ("S -> 'a' [0.5]", "line 1: probabilities of S sum to 0.5"),
        ("S -> 'a' [0.5]\nS -> 'b' [0.4]", "line 1: probabilities of S sum to 0.9"),
        ("S -> 'a' [0.5] | 'b' [0.5]\nT -> X [1.0]", "line 2: nonterminal X has no rule"),
        ("S -> 'a'", "line 1: alternative without [probability]"),
        ("S -> [1.0]", "line 1: empty right-hand side"),
        ("S 'a' [1.0]", "line 1: expected 'LHS -> ...'"),
        ("S -> 'a' [x]", "line 1: bad probability"),
        ("S -> 'a' [1.5]", "line 1: probability [1.5] not in (0, 1]"),
        ("\n\nS -> 'a' [1.0] ; ", "line 3: unexpected ';'"),
        ("S -> 'a' [0.5] | 'a' [0.5]", "line 1: duplicate production"),
        ("S -> 'a' [1.0] 'b'", "line 1: symbol after the probability"),
        ("S -> S [1.0]", "chain with probability one"),
    ],
)
def test_errors(text: str, fragment: str) -> None:
    with pytest.raises(ConfigError) as e:
        parse_grammar(text)
    assert fragment in str(e.value)


def test_unknown_terminal_names_the_line() -> None:
    with pytest.raises(ConfigError, match="line 2: unknown terminal 'jump'"):
        parse_grammar("S -> 'stand' A [1.0]\nA -> 'jump' [1.0]", classes=["stand", "wave"])


def test_tolerance() -> None:
    parse_grammar("S -> 'a' [0.3333333] | 'b' [0.6666667]")
    with pytest.raises(ConfigError):
        parse_grammar("S -> 'a' [0.333] | 'b' [0.666]")


def test_load_grammar_errors_name_the_file(tmp_path: object) -> None:
    with pytest.raises(ConfigError, match=r"missing\.pcfg"):
        load_grammar("/nonexistent/missing.pcfg")


@given(st.text(alphabet="SAB->|[]0.15 'ab\"#\n", max_size=80))
def test_garbage_is_a_config_error(text: str) -> None:
    try:
        g = parse_grammar(text)
    except ConfigError:
        return
    assert g.rules
    for a in range(len(g.nonterminals)):
        assert abs(sum(g.rules[i].prob for i in g.rules_by_lhs[a]) - 1.0) <= 1e-6


@given(st.lists(st.integers(1, 9), min_size=1, max_size=4), st.sampled_from(["'", '"']))
def test_round_trip(weights: list[int], quote: str) -> None:
    total = sum(weights)
    alts = [f"{quote}t{i}{quote} S [{w / total!r}]" for i, w in enumerate(weights)]
    text = "S -> " + " | ".join([*alts[:-1], f"{quote}end{quote} [{weights[-1] / total!r}]"])
    g = parse_grammar(text)
    assert np.isclose(sum(r.prob for r in g.rules), 1.0)
    assert len(g.rules) == len(weights)
    assert g.classes[-1] == "end"
