"""The Generalized Earley Parser: best-first search over the grammar's prefix tree.

Each tree node is a prefix ``l`` with its Earley column (grammar probabilities)
and its GEP column (:mod:`hrc.gep.columns`). The search pops the node with the
highest prefix probability and stops when that is no higher than the best
parsing probability found: no extension of any unexpanded node can beat it
(exact when ``Grammar.repeat_free``: then ``p(l x...) <= p(l...)``).

End rule: ``complete_only=True`` (offline) lets a prefix end only where it is a
whole sentence of the grammar; ``False`` (online, and what the references do)
lets any prefix end, for a stream that is still going.

:func:`parse` is the offline parser (whole matrix). :class:`OnlineParser` keeps
the tree between frames: a frame updates every node's column in one vectorised
step, and the search resumes from the kept frontier instead of the root.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from hrc.errors import ConfigError
from hrc.gep.columns import NEG_INF, FloatArray, child_column, log_probs, root_column
from hrc.gep.earley import Column
from hrc.gep.grammar import Grammar
from hrc.gep.labels import viterbi_labels

IntArray = npt.NDArray[np.intp]


@dataclass(frozen=True, slots=True)
class ParseResult:
    """What :func:`parse` returns. ``log_prob`` is -inf when no sentence fits."""

    sentence: tuple[str, ...]
    classes: tuple[int, ...]
    log_prob: float
    labels: tuple[int, ...]
    segment_ends: tuple[int, ...]
    exact: bool
    nodes: int


def _trans(parent: Column, child: Column, prior: bool) -> float:
    return child.log_prefix - parent.log_prefix if prior else 0.0


def _endable(col: Column, complete_only: bool) -> bool:
    return col.depth > 0 and (col.complete or not complete_only)


def parse(
    grammar: Grammar,
    probs: npt.ArrayLike,
    *,
    prior: bool = False,
    complete_only: bool = True,
    max_nodes: int = 100_000,
) -> ParseResult:
    """Best sentence for a T x C probability matrix, its log probability and labels.

    ``max_nodes`` bounds the tree; when it stops the search, ``exact`` is False."""
    logy = log_probs(probs, grammar.n_classes)
    n_frames = logy.shape[0]
    root = Column.root(grammar)
    cols: list[FloatArray] = [root_column(n_frames)]
    earley: list[Column] = [root]
    heap: list[tuple[float, int]] = [(-0.0, 0)]
    best, best_node = NEG_INF, -1
    exact = grammar.repeat_free
    while heap:
        neg_pre, node = heapq.heappop(heap)
        if -neg_pre <= best or -neg_pre == NEG_INF:
            break
        if len(earley) >= max_nodes:
            exact = False
            break
        parent = earley[node]
        for k in parent.next_terminals():
            child = parent.scan(k)
            if child is None:  # next_terminals only lists scannable symbols
                continue
            col, pre = child_column(cols[node], logy[:, k], _trans(parent, child, prior))
            cols.append(col)
            earley.append(child)
            idx = len(earley) - 1
            if _endable(child, complete_only) and col[-1] > best:
                best, best_node = float(col[-1]), idx
            if pre > NEG_INF and child.depth < n_frames:
                heapq.heappush(heap, (-pre, idx))
    return _result(grammar, logy, earley, best_node, best, exact, len(earley))


def _result(  # noqa: PLR0917 (one private call site)
    grammar: Grammar,
    logy: FloatArray,
    earley: Sequence[Column],
    node: int,
    log_prob: float,
    exact: bool,
    nodes: int,
) -> ParseResult:
    if node < 0:
        return ParseResult((), (), NEG_INF, (), (), exact, nodes)
    classes = earley[node].prefix
    labels, ends, _ = viterbi_labels(logy, classes)
    return ParseResult(
        sentence=tuple(grammar.classes[k] for k in classes),
        classes=classes,
        log_prob=log_prob,
        labels=tuple(labels),
        segment_ends=tuple(ends),
        exact=exact,
        nodes=nodes,
    )


def prefix_log_probs(
    grammar: Grammar, probs: npt.ArrayLike, prefix: Sequence[int], *, prior: bool = False
) -> tuple[FloatArray, float]:
    """(log p(l, t) for t = 0..T-1, log p(l...)) of one prefix, computed directly."""
    logy = log_probs(probs, grammar.n_classes)
    col_e = Column.root(grammar)
    col = root_column(logy.shape[0])
    pre = 0.0
    for k in prefix:
        nxt = col_e.scan(k)
        if nxt is None:
            return np.full(logy.shape[0], NEG_INF), NEG_INF
        col, pre = child_column(col, logy[:, k], _trans(col_e, nxt, prior))
        col_e = nxt
    return col[1:], pre


@dataclass(frozen=True, slots=True)
class ParseState:
    """The online parser's answer after a frame (what the daemon reads).

    ``segment_prob`` is p(l ends at t) / p(l...): how much of the best prefix's mass
    has its last symbol still running at this frame. ``next_probs[k]`` is the
    probability that the next symbol is class k (the current one continuing when
    the grammar allows nothing after the prefix); ``end_prob`` is
    p(l | G) / p(l... | G), the grammar's chance that the sentence stops here.
    ``exact`` is False when a budget (nodes, expansions per frame) cut the search.
    """

    t: int
    prefix: tuple[str, ...]
    classes: tuple[int, ...]
    log_prob: float
    log_prefix_prob: float
    segment: str | None
    segment_class: int | None
    segment_prob: float
    next_probs: tuple[float, ...]
    end_prob: float
    exact: bool
    nodes: int
    expansions: int

    def next_symbol(self, names: Sequence[str]) -> dict[str, float]:
        return dict(zip(names, self.next_probs, strict=True))


def next_symbol_probs(col: Column, n_classes: int, epsilon: float = 1e-10) -> list[float]:
    """Next-symbol distribution after the prefix of ``col``: p(k | l, G) smoothed by
    ``epsilon``; when nothing may follow, the last symbol continues (as the PAMI
    reference's ``future_predict``). The references add epsilon to the absolute
    forward probabilities, which makes the smoothing weigh more as prefixes grow;
    here it is added to the conditional, so results differ from theirs by < 1e-8."""
    p = [epsilon] * n_classes
    nxt = col.next_terminals()
    if nxt:
        for k, lp in nxt.items():
            p[k] += math.exp(lp - col.log_prefix)
    elif col.prefix:
        p[col.prefix[-1]] = 1.0
    total = sum(p)
    return [v / total for v in p]


class OnlineParser:
    """Frame-by-frame GEP: ``push(row) -> ParseState``, ``reset()``.

    Per frame: one vectorised update of every kept node (O(N) numpy work, N the
    nodes), then the search resumes from the kept frontier; when the previous
    best still beats every unexpanded node's prefix probability nothing is
    expanded. A new node costs O(T) numpy work (its column from the parent's
    history). ``max_nodes`` bounds N: beyond it the lowest unexpanded leaves are
    dropped (the result is no longer proven exact); ``max_expansions`` bounds the
    search work of one frame (it resumes on the next). Memory: O(N) plus O(T) per
    unexpanded node (the history its children will need)."""

    def __init__(
        self,
        grammar: Grammar,
        *,
        prior: bool = True,
        complete_only: bool = False,
        max_nodes: int = 2048,
        max_expansions: int = 64,
        epsilon: float = 1e-10,
    ) -> None:
        if max_nodes < 2 or max_expansions < 1:
            raise ConfigError("max_nodes must be >= 2 and max_expansions >= 1")
        self.grammar = grammar
        self.prior = prior
        self.complete_only = complete_only
        self.max_nodes = max_nodes
        self.max_expansions = max_expansions
        self.epsilon = epsilon
        self.reset()

    def reset(self) -> None:
        """Forget every frame (a new task episode)."""
        cap = 64
        self._n = 0
        self._t = 0  # frames seen
        self._logy = np.empty((256, self.grammar.n_classes))
        self._cur = np.full(cap, NEG_INF)  # log p(l, last frame)
        self._pre = np.full(cap, NEG_INF)  # log p(l...)
        self._trans = np.zeros(cap)
        self._parent = np.zeros(cap, dtype=np.intp)
        self._sym = np.zeros(cap, dtype=np.intp)
        self._open = np.zeros(cap, dtype=bool)  # alive and not expanded
        self._alive = np.zeros(cap, dtype=bool)
        self._endable = np.zeros(cap, dtype=bool)
        self._earley: list[Column | None] = []
        self._hist: dict[int, FloatArray] = {}  # open nodes: column over frames -1..t
        self._free: list[int] = []
        self._lossy = not self.grammar.repeat_free
        self._best = -1
        root = Column.root(self.grammar)
        self._add(root, parent=0, sym=0, trans=0.0, col=root_column(0), pre=0.0)
        self._cur[0] = 0.0  # p(eps, frame -1) = 1

    # -- node table ----------------------------------------------------------
    def _grow(self) -> None:
        cap = len(self._cur) * 2
        for name, fill in (("_cur", NEG_INF), ("_pre", NEG_INF), ("_trans", 0.0)):
            old = getattr(self, name)
            new = np.full(cap, fill)
            new[: len(old)] = old
            setattr(self, name, new)
        for name in ("_parent", "_sym", "_open", "_alive", "_endable"):
            old = getattr(self, name)
            new = np.zeros(cap, dtype=old.dtype)
            new[: len(old)] = old
            setattr(self, name, new)

    def _add(
        self, col_e: Column, *, parent: int, sym: int, trans: float, col: FloatArray, pre: float
    ) -> int:
        if self._free:
            i = self._free.pop()
            self._earley[i] = col_e
        else:
            if self._n == len(self._cur):
                self._grow()
            i = self._n
            self._n += 1
            self._earley.append(col_e)
        self._cur[i] = col[-1]
        self._pre[i] = pre
        self._trans[i] = trans
        self._parent[i] = parent
        self._sym[i] = sym
        self._alive[i] = True
        self._open[i] = True
        self._endable[i] = _endable(col_e, self.complete_only)
        self._hist[i] = col
        return i

    def _expand(self, node: int) -> None:
        parent = self._earley[node]
        if parent is None:
            return
        hist = self._hist.pop(node)
        self._open[node] = False
        t = self._t
        for k in parent.next_terminals():
            child = parent.scan(k)
            if child is None:
                continue
            trans = _trans(parent, child, self.prior)
            col, pre = child_column(hist[: t + 1], self._logy[:t, k], trans)
            self._add(child, parent=node, sym=k, trans=trans, col=col, pre=pre)

    def _prune(self) -> None:
        """Drop the open leaves with the lowest prefix probability down to 3/4 of
        the budget (never the best node); the search is no longer exact."""
        open_idx = np.flatnonzero(self._open[: self._n])
        open_idx = open_idx[open_idx != self._best]
        excess = int(self._alive[: self._n].sum()) - (3 * self.max_nodes) // 4
        if excess <= 0 or len(open_idx) == 0:
            return
        drop = open_idx[np.argsort(self._pre[open_idx])[: min(excess, len(open_idx))]]
        self._lossy = True
        for i in drop.tolist():
            self._alive[i] = False
            self._open[i] = False
            self._endable[i] = False
            self._cur[i] = NEG_INF
            self._pre[i] = NEG_INF
            self._earley[i] = None
            self._hist.pop(i, None)
            self._free.append(i)

    # -- frames ----------------------------------------------------------------
    def push(self, row: npt.ArrayLike) -> ParseState:
        """Append one frame of class probabilities; return the parse so far."""
        y = log_probs(np.asarray(row, dtype=np.float64).reshape(1, -1), self.grammar.n_classes)[0]
        t = self._t
        if t == len(self._logy):
            self._logy = np.concatenate([self._logy, np.empty_like(self._logy)])
        self._logy[t] = y
        n = self._n
        prev = self._cur[:n].copy()
        alive = self._alive[:n]
        sym, par, trans = self._sym[:n], self._parent[:n], self._trans[:n]
        into = trans + prev[par]
        ly = y[sym]
        with np.errstate(invalid="ignore"):
            cur = ly + np.logaddexp(prev, into)
            pre = np.logaddexp(self._pre[:n], into + ly)
        cur[0] = NEG_INF  # the empty prefix ends nowhere after frame -1
        pre[0] = 0.0
        self._cur[:n] = np.where(alive, cur, NEG_INF)
        self._pre[:n] = np.where(alive, pre, NEG_INF)
        self._t = t + 1
        for i, h in self._hist.items():
            col = h
            if len(h) < self._t + 1:
                col = np.empty(max(2 * len(h), self._t + 1))
                col[: len(h)] = h
                self._hist[i] = col
            col[self._t] = self._cur[i]
        return self._search()

    def _search(self) -> ParseState:
        expansions = 0
        exact = True
        while True:
            n = self._n
            scores = np.where(self._endable[:n], self._cur[:n], NEG_INF)
            best = int(np.argmax(scores)) if n else -1
            best_lp = float(scores[best]) if best >= 0 else NEG_INF
            if best_lp == NEG_INF:
                best = -1
            self._best = best
            bound = np.where(self._open[:n], self._pre[:n], NEG_INF)
            # a node deeper than the frames seen has every probability zero
            cand = int(np.argmax(bound))
            cand_lp = float(bound[cand])
            if cand_lp <= best_lp or cand_lp == NEG_INF:
                break
            if expansions >= self.max_expansions:
                exact = False
                break
            if int(self._alive[:n].sum()) >= self.max_nodes:
                self._prune()
                if int(self._alive[: self._n].sum()) >= self.max_nodes:
                    exact = False
                    break
            self._expand(cand)
            expansions += 1
        return self._state(exact and not self._lossy, expansions)

    def _state(self, exact: bool, expansions: int) -> ParseState:
        g = self.grammar
        nodes = int(self._alive[: self._n].sum())
        b = self._best
        col = self._earley[b] if b >= 0 else None
        if col is None:
            root = self._earley[0]
            probs = next_symbol_probs(root, g.n_classes, self.epsilon) if root else []
            return ParseState(self._t - 1, (), (), NEG_INF, NEG_INF, None, None, 0.0,
                              tuple(probs), 0.0, exact, nodes, expansions)
        lp, pre = float(self._cur[b]), float(self._pre[b])
        k = col.prefix[-1]
        return ParseState(
            t=self._t - 1,
            prefix=tuple(g.classes[c] for c in col.prefix),
            classes=col.prefix,
            log_prob=lp,
            log_prefix_prob=pre,
            segment=g.classes[k],
            segment_class=k,
            segment_prob=math.exp(lp - pre) if pre > NEG_INF else 0.0,
            next_probs=tuple(next_symbol_probs(col, g.n_classes, self.epsilon)),
            end_prob=math.exp(col.log_sentence - col.log_prefix) if col.complete else 0.0,
            exact=exact,
            nodes=nodes,
            expansions=expansions,
        )

    # -- queries -------------------------------------------------------------
    @property
    def frames(self) -> int:
        return self._t

    def labels(self) -> tuple[list[int], list[int]]:
        """Viterbi frame labels and segment ends of the current best prefix."""
        col = self._earley[self._best] if self._best >= 0 else None
        if col is None:
            return [], []
        labels, ends, _ = viterbi_labels(self._logy[: self._t], col.prefix)
        return labels, ends

    def class_log_probs(self) -> FloatArray:
        """log of the summed p(l, t) of every kept prefix, grouped by its last symbol:
        the grammar-filtered evidence that the current frame belongs to each class
        (normalise for a posterior; -inf where no kept prefix ends in that class).
        The robot daemon's GEP decoder commits on it (hrc.robot.intent.gep_decoder)."""
        n = self._n
        keep = self._alive[:n].copy()
        keep[0] = False  # the empty prefix ends nowhere after frame -1
        out = np.full(self.grammar.n_classes, NEG_INF)
        np.logaddexp.at(out, self._sym[:n][keep], self._cur[:n][keep])
        return out

    def node_log_probs(self, prefix: Sequence[int]) -> tuple[float, float] | None:
        """(log p(l, t), log p(l...)) of a kept node, None when it is not in the tree."""
        node = 0
        for k in prefix:
            kids = np.flatnonzero(
                self._alive[: self._n] & (self._parent[: self._n] == node)
                & (self._sym[: self._n] == k)
            )
            kids = kids[kids != 0]
            if len(kids) == 0:
                return None
            node = int(kids[0])
        return float(self._cur[node]), float(self._pre[node])
