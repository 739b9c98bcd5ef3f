"""Earley columns with Stolcke's forward and inner probabilities, in log space.

A :class:`Column` is the set of Earley states after a prefix ``l`` of terminals
has been scanned. It gives the grammar's prefix probability ``p(l... | G)`` (sum
of the forward probabilities of the scanned states), the probability that ``l``
is a whole sentence ``p(l | G)`` (inner probability of the completed start
state), and ``p(l k... | G)`` for every next terminal ``k`` (Stolcke 1995).

Prediction uses the left-corner closure R_L and completion the unit closure R_U
from :class:`~hrc.gep.grammar.Grammar`, so left-recursive grammars
(``S -> S G | G``) need no fixed-point loop. Probabilities are logs because a
long stream's prefix probability underflows a double after a few hundred symbols.
Columns form a tree (one per prefix); each keeps a reference to its ancestors,
which completion needs.
"""

from __future__ import annotations

import heapq
import math

from hrc.gep.grammar import Grammar, Symbol

NEG_INF = -math.inf
_START = -1  # the dummy rule "$ -> S" (nonterminal 0 is the start symbol)
Key = tuple[int, int, int]  # (rule, dot, start column)


def logaddexp(a: float, b: float) -> float:
    if a == NEG_INF:
        return b
    if b == NEG_INF:
        return a
    if a > b:
        return a + math.log1p(math.exp(b - a))
    return b + math.log1p(math.exp(a - b))


class Column:
    """Earley states after scanning ``depth`` terminals (the prefix)."""

    __slots__ = (
        "_completed_start",
        "_next_terminal",
        "_path",
        "_states",
        "_waiting",
        "depth",
        "grammar",
        "log_prefix",
        "prefix",
    )

    def __init__(
        self,
        grammar: Grammar,
        path: tuple[Column, ...],
        prefix: tuple[int, ...],
        scanned: dict[Key, list[float]],
    ) -> None:
        self.grammar = grammar
        self._path = (*path, self)
        self.prefix = prefix
        self.depth = len(prefix)
        self._states = scanned
        self._completed_start = NEG_INF
        total = NEG_INF
        for a, _ in scanned.values():
            total = logaddexp(total, a)
        self.log_prefix = 0.0 if not prefix else total
        self._complete()
        self._predict()
        self._index()

    @classmethod
    def root(cls, grammar: Grammar) -> Column:
        return cls(grammar, (), (), {(_START, 0, 0): [0.0, 0.0]})

    # -- Earley operations -------------------------------------------------
    def _rhs(self, rule: int) -> tuple[Symbol, ...]:
        if rule == _START:
            return (Symbol(False, 0),)
        return self.grammar.rules[rule].rhs

    def _is_unit(self, rule: int) -> bool:
        rhs = self._rhs(rule)
        return len(rhs) == 1 and not rhs[0].terminal

    def _complete(self) -> None:
        """Completion, completers taken by decreasing start column: with no
        epsilon rules and unit chains folded into R_U, every contribution to a
        state comes from a completer that starts strictly later."""
        g = self.grammar
        heap: list[tuple[int, Key]] = []
        queued: set[Key] = set()
        for key in self._states:
            rule, dot, start = key
            if dot == len(self._rhs(rule)) and not self._is_unit(rule):
                heap.append((-start, key))
                queued.add(key)
        heapq.heapify(heap)
        while heap:
            _, key = heapq.heappop(heap)
            rule, _, start = key
            y = g.rules[rule].lhs
            gamma_y = self._states[key][1]
            origin = self._path[start]
            for z, waiters in origin._waiting.items():
                r_u = g.unit_closure[z, y]
                if r_u <= 0.0:
                    continue
                w = math.log(r_u) + gamma_y
                for wkey in waiters:
                    wa, wg = origin._states[wkey]
                    nkey = (wkey[0], wkey[1] + 1, wkey[2])
                    cur = self._states.get(nkey)
                    if cur is None:
                        self._states[nkey] = [wa + w, wg + w]
                    else:
                        cur[0] = logaddexp(cur[0], wa + w)
                        cur[1] = logaddexp(cur[1], wg + w)
                    if nkey[0] == _START:
                        continue
                    whole = nkey[1] == len(self._rhs(nkey[0]))
                    if whole and not self._is_unit(nkey[0]) and nkey not in queued:
                        queued.add(nkey)
                        heapq.heappush(heap, (-nkey[2], nkey))
        done = self._states.get((_START, 1, 0))
        if done is not None:
            self._completed_start = done[1]

    def _predict(self) -> None:
        g = self.grammar
        here = self.depth
        sources = [
            (k, v[0]) for k, v in self._states.items()
            if k[1] < len(self._rhs(k[0])) and not self._rhs(k[0])[k[1]].terminal
        ]
        for (rule, dot, _), alpha in sources:
            z = self._rhs(rule)[dot].index
            for y in range(len(g.nonterminals)):
                r_l = g.left_closure[z, y]
                if r_l <= 0.0:
                    continue
                base = alpha + math.log(r_l)
                for ri in g.rules_by_lhs[y]:
                    lp = math.log(g.rules[ri].prob)
                    key = (ri, 0, here)
                    cur = self._states.get(key)
                    if cur is None:
                        self._states[key] = [base + lp, lp]
                    else:
                        cur[0] = logaddexp(cur[0], base + lp)

    def _index(self) -> None:
        self._waiting: dict[int, list[Key]] = {}
        self._next_terminal: dict[int, float] = {}
        for key, (alpha, _) in self._states.items():
            rhs = self._rhs(key[0])
            if key[1] == len(rhs):
                continue
            sym = rhs[key[1]]
            if sym.terminal:
                self._next_terminal[sym.index] = logaddexp(
                    self._next_terminal.get(sym.index, NEG_INF), alpha
                )
            else:
                self._waiting.setdefault(sym.index, []).append(key)

    # -- queries -------------------------------------------------------------
    @property
    def log_sentence(self) -> float:
        """log p(l | G): the prefix is a whole sentence (-inf when it is not)."""
        return self._completed_start

    @property
    def complete(self) -> bool:
        return self._completed_start > NEG_INF

    def next_terminals(self) -> dict[int, float]:
        """class index k -> log p(l k... | G), for every k the grammar allows next."""
        return dict(self._next_terminal)

    def scan(self, k: int) -> Column | None:
        """The column after terminal ``k``; None when the grammar forbids it here."""
        if k not in self._next_terminal:
            return None
        scanned: dict[Key, list[float]] = {}
        for key, (alpha, gamma) in self._states.items():
            rhs = self._rhs(key[0])
            if key[1] < len(rhs) and rhs[key[1]].terminal and rhs[key[1]].index == k:
                scanned[(key[0], key[1] + 1, key[2])] = [alpha, gamma]
        return Column(self.grammar, self._path, (*self.prefix, k), scanned)


def grammar_prefix_log_prob(grammar: Grammar, prefix: tuple[int, ...]) -> float:
    """log p(prefix... | G) by scanning from the root (-inf when ungrammatical)."""
    col = Column.root(grammar)
    for k in prefix:
        nxt = col.scan(k)
        if nxt is None:
            return NEG_INF
        col = nxt
    return col.log_prefix
