"""Stochastic context-free grammars in NLTK's ``PCFG.fromstring`` text format.

One production group a line: ``LHS -> rhs [p] | rhs [p] ...``; terminals are
quoted (``'wave'`` or ``"wave"``), nonterminals are bare identifiers, ``#`` starts
a comment. The first left-hand side is the start symbol. One extension: a line
``%classes a b c`` fixes the classifier's class order (terminal name -> column).
Without it (and without ``classes=``), terminals written as integers are their own
class index and other terminals take columns in order of first appearance.

Everything wrong is a :class:`~hrc.errors.ConfigError` naming the line.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from hrc.errors import ConfigError

PROB_TOLERANCE = 1e-6
_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_\-]*")
_TOKEN = re.compile(
    r"""\s*(?:(?P<arrow>->)|(?P<bar>\|)|(?P<prob>\[[^\]]*\])|'(?P<sq>[^']*)'|"(?P<dq>[^"]*)"|(?P<ident>[A-Za-z_][A-Za-z0-9_\-]*)|(?P<bad>\S))"""
)


@dataclass(frozen=True, slots=True)
class Symbol:
    """A grammar symbol: a nonterminal (``index`` into the grammar's nonterminals)
    or a terminal (``index`` = its class column)."""

    terminal: bool
    index: int


@dataclass(frozen=True, slots=True)
class Rule:
    lhs: int
    rhs: tuple[Symbol, ...]
    prob: float
    line: int


@dataclass(frozen=True, slots=True)
class Grammar:
    """A validated PCFG; nonterminal 0 is the start symbol.

    ``left_closure[X, Y]`` and ``unit_closure[X, Y]`` are Stolcke's R_L and R_U
    (reflexive, transitive left-corner and unit-production closures), used by
    :mod:`hrc.gep.earley` so left recursion and unit cycles cost nothing per step.
    """

    nonterminals: tuple[str, ...]
    classes: tuple[str, ...]
    rules: tuple[Rule, ...]
    rules_by_lhs: tuple[tuple[int, ...], ...]
    left_closure: np.ndarray
    unit_closure: np.ndarray
    repeat_free: bool

    @property
    def n_classes(self) -> int:
        return len(self.classes)

    def class_index(self, name: str) -> int:
        try:
            return self.classes.index(name)
        except ValueError:
            known = ", ".join(self.classes)
            raise ConfigError(f"unknown terminal {name!r} (classes: {known})") from None


def _tokens(text: str, line_no: int, source: str) -> list[tuple[str, str]]:
    out: list[tuple[str, str]] = []
    pos = 0
    text = text.rstrip()
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if m is None:  # only trailing blanks are left
            break
        kind = m.lastgroup or "bad"
        value = m.group(kind) if kind != "bad" else m.group("bad")
        if kind == "bad":
            raise ConfigError(f"line {line_no}: unexpected {value!r}", source=source)
        out.append(("term" if kind in ("sq", "dq") else kind, value))
        pos = m.end()
    return out


def _strip_comment(line: str) -> str:
    """The line up to a ``#`` that is outside quotes."""
    quote = ""
    for i, ch in enumerate(line):
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch == "#":
            return line[:i]
    return line


def _prob(token: str, line_no: int, source: str) -> float:
    try:
        p = float(token[1:-1])
    except ValueError:
        raise ConfigError(f"line {line_no}: bad probability {token}", source=source) from None
    if not (0.0 < p <= 1.0) or math.isnan(p):
        raise ConfigError(f"line {line_no}: probability {token} not in (0, 1]", source=source)
    return p


def _closure(p: np.ndarray, what: str, source: str) -> np.ndarray:
    eye = np.eye(p.shape[0])
    try:
        r = np.linalg.inv(eye - p)
    except np.linalg.LinAlgError:
        raise ConfigError(f"{what} chain with probability one (the grammar never terminates)",
                          source=source) from None
    if not np.all(np.isfinite(r)) or np.any(r < -1e-9):
        raise ConfigError(f"{what} chain with probability one (the grammar never terminates)",
                          source=source)
    return np.maximum(r, 0.0)


def _first_last(rules: Sequence[Rule], n_nt: int) -> tuple[list[set[int]], list[set[int]]]:
    """Terminals that can start / end a string derived from each nonterminal (no epsilon)."""
    first: list[set[int]] = [set() for _ in range(n_nt)]
    last: list[set[int]] = [set() for _ in range(n_nt)]
    changed = True
    while changed:
        changed = False
        for r in rules:
            for sets, sym in ((first, r.rhs[0]), (last, r.rhs[-1])):
                add = {sym.index} if sym.terminal else sets[sym.index]
                if not add <= sets[r.lhs]:
                    sets[r.lhs] |= add
                    changed = True
    return first, last


def _repeat_free(rules: Sequence[Rule], n_nt: int) -> bool:
    """True when no sentence holds the same terminal twice in a row: then the
    prefix probability bounds every extension and best-first pruning is exact."""
    first, last = _first_last(rules, n_nt)
    for r in rules:
        for a, b in zip(r.rhs, r.rhs[1:], strict=False):
            ends = {a.index} if a.terminal else last[a.index]
            starts = {b.index} if b.terminal else first[b.index]
            if ends & starts:
                return False
    return True


def parse_grammar(
    text: str, *, classes: Sequence[str] | None = None, source: str = "<grammar>"
) -> Grammar:
    """Parse and validate PCFG text; ``classes`` fixes the terminal -> column map."""
    raw: list[tuple[str, list[tuple[list[tuple[str, str]], float]], int]] = []
    declared: list[str] | None = list(classes) if classes is not None else None
    for line_no, line in enumerate(text.splitlines(), 1):
        body = _strip_comment(line)
        if not body.strip():
            continue
        if body.lstrip().startswith("%classes"):
            names = body.split()[1:]
            if not names:
                raise ConfigError(f"line {line_no}: %classes needs names", source=source)
            if declared is None:
                declared = names
            continue
        toks = _tokens(body, line_no, source)
        if len(toks) < 2 or toks[0][0] != "ident" or toks[1][0] != "arrow":
            raise ConfigError(f"line {line_no}: expected 'LHS -> ...'", source=source)
        alts: list[tuple[list[tuple[str, str]], float]] = []
        cur: list[tuple[str, str]] = []
        prob: float | None = None
        for kind, value in [*toks[2:], ("bar", "|")]:
            if kind == "bar":
                if not cur:
                    raise ConfigError(f"line {line_no}: empty right-hand side "
                                      "(epsilon rules are not supported)", source=source)
                if prob is None:
                    raise ConfigError(f"line {line_no}: alternative without [probability]",
                                      source=source)
                alts.append((cur, prob))
                cur, prob = [], None
            elif kind == "prob":
                if prob is not None:
                    raise ConfigError(f"line {line_no}: two probabilities", source=source)
                prob = _prob(value, line_no, source)
            elif kind == "arrow":
                raise ConfigError(f"line {line_no}: a second '->'", source=source)
            else:
                if prob is not None:
                    raise ConfigError(f"line {line_no}: symbol after the probability",
                                      source=source)
                cur.append((kind, value))
        raw.append((toks[0][1], alts, line_no))
    if not raw:
        raise ConfigError("no productions", source=source)

    nonterminals: list[str] = []
    for lhs, _, _ in raw:
        if lhs not in nonterminals:
            nonterminals.append(lhs)
    term_names: list[str] = []
    for _, alts, _ in raw:
        for syms, _ in alts:
            for kind, value in syms:
                if kind == "term" and value not in term_names:
                    term_names.append(value)
    if declared is None:
        if term_names and all(t.isdigit() for t in term_names):
            n = max(int(t) for t in term_names) + 1
            declared = [str(i) for i in range(n)]
        else:
            declared = term_names
    if len(set(declared)) != len(declared):
        raise ConfigError(f"duplicate class names in {declared}", source=source)

    rules: list[Rule] = []
    seen: set[tuple[int, tuple[Symbol, ...]]] = set()
    for lhs, alts, line_no in raw:
        lhs_i = nonterminals.index(lhs)
        for syms, p in alts:
            rhs: list[Symbol] = []
            for kind, value in syms:
                if kind == "term":
                    if value not in declared:
                        raise ConfigError(f"line {line_no}: unknown terminal {value!r} "
                                          f"(classes: {', '.join(declared)})", source=source)
                    rhs.append(Symbol(True, declared.index(value)))
                else:
                    if value not in nonterminals:
                        raise ConfigError(f"line {line_no}: nonterminal {value} has no rule",
                                          source=source)
                    rhs.append(Symbol(False, nonterminals.index(value)))
            key = (lhs_i, tuple(rhs))
            if key in seen:
                raise ConfigError(f"line {line_no}: duplicate production for {lhs}",
                                  source=source)
            seen.add(key)
            rules.append(Rule(lhs_i, tuple(rhs), p, line_no))

    n = len(nonterminals)
    by_lhs: list[list[int]] = [[] for _ in range(n)]
    for i, r in enumerate(rules):
        by_lhs[r.lhs].append(i)
    for a in range(n):
        total = sum(rules[i].prob for i in by_lhs[a])
        if abs(total - 1.0) > PROB_TOLERANCE:
            at = rules[by_lhs[a][0]].line
            raise ConfigError(f"line {at}: probabilities of {nonterminals[a]} sum to "
                              f"{total:.9g}, not 1", source=source)
    p_left = np.zeros((n, n))
    p_unit = np.zeros((n, n))
    for r in rules:
        if not r.rhs[0].terminal:
            p_left[r.lhs, r.rhs[0].index] += r.prob
            if len(r.rhs) == 1:
                p_unit[r.lhs, r.rhs[0].index] += r.prob
    return Grammar(
        nonterminals=tuple(nonterminals),
        classes=tuple(declared),
        rules=tuple(rules),
        rules_by_lhs=tuple(tuple(b) for b in by_lhs),
        left_closure=_closure(p_left, "left-recursive", source),
        unit_closure=_closure(p_unit, "unit-production", source),
        repeat_free=_repeat_free(rules, n),
    )


def load_grammar(path: str, *, classes: Sequence[str] | None = None) -> Grammar:
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except OSError as e:
        raise ConfigError(f"cannot read grammar: {e.strerror}", source=path) from None
    return parse_grammar(text, classes=classes, source=path)


def builtin_grammar(name: str) -> str:
    """Text of a grammar shipped in ``hrc/grammars`` (e.g. ``"gestures"``)."""
    from importlib import resources  # noqa: PLC0415

    try:
        return (resources.files("hrc") / "grammars" / f"{name}.pcfg").read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"no built-in grammar {name!r}") from None
