"""GEP against brute-force enumeration on small random grammars and matrices.

Every segmentation of T frames into |l| segments is enumerated for the parsing
and prefix probabilities, every sentence of an acyclic grammar for the grammar
prefix probabilities, and every prefix for the best parse; the online parser
must agree with the offline one frame by frame.
"""

from __future__ import annotations

import itertools
import math
from collections import defaultdict

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from hrc.gep import OnlineParser, parse, parse_grammar, prefix_log_probs
from hrc.gep.earley import grammar_prefix_log_prob
from hrc.gep.grammar import Grammar

TOL = 1e-9
N_CLASSES = 3


@st.composite
def grammars(draw: st.DrawFn) -> str:
    """An acyclic PCFG over terminals '0'..'2' (A_i only uses A_j with j > i)."""
    n_nt = draw(st.integers(1, 3))
    lines = []
    for i in range(n_nt):
        n_alt = draw(st.integers(1, 3))
        alts: set[tuple[str, ...]] = set()
        for _ in range(n_alt):
            length = draw(st.integers(1, 2))
            syms = []
            for _ in range(length):
                pool = [f"'{c}'" for c in range(N_CLASSES)] + [f"A{j}" for j in range(i + 1, n_nt)]
                syms.append(draw(st.sampled_from(pool)))
            alts.add(tuple(syms))
        weights = [draw(st.integers(1, 5)) for _ in alts]
        total = sum(weights)
        body = " | ".join(f"{' '.join(a)} [{w / total!r}]" for a, w in zip(sorted(alts), weights,
                                                                             strict=True))
        lines.append(f"A{i} -> {body}")
    return "\n".join(lines)


matrices = st.integers(1, 5).flatmap(
    lambda t: st.lists(
        st.lists(st.floats(0.01, 1.0), min_size=N_CLASSES, max_size=N_CLASSES),
        min_size=t, max_size=t,
    )
).map(lambda rows: np.asarray(rows) / np.asarray(rows).sum(axis=1, keepdims=True))


def sentences(g: Grammar) -> dict[tuple[int, ...], float]:
    def expand(nt: int) -> dict[tuple[int, ...], float]:
        out: dict[tuple[int, ...], float] = defaultdict(float)
        for ri in g.rules_by_lhs[nt]:
            r = g.rules[ri]
            parts: list[dict[tuple[int, ...], float]] = [
                {(s.index,): 1.0} if s.terminal else expand(s.index) for s in r.rhs
            ]
            for combo in itertools.product(*(p.items() for p in parts)):
                seq = tuple(x for c in combo for x in c[0])
                out[seq] += r.prob * math.prod(c[1] for c in combo)
        return out

    return dict(expand(0))


def compositions(total: int, parts: int) -> list[list[int]]:
    if parts == 0:
        return [[]] if total == 0 else []
    return [
        [first, *rest]
        for first in range(1, total - parts + 2)
        for rest in compositions(total - first, parts - 1)
    ]


def brute_parsing(y: np.ndarray, frames: int, seq: tuple[int, ...]) -> float:
    """Sum over segmentations of frames 0..frames-1 into len(l) segments."""
    total = 0.0
    for comp in compositions(frames, len(seq)):
        p, t = 1.0, 0
        for k, length in zip(seq, comp, strict=True):
            p *= float(np.prod(y[t : t + length, k]))
            t += length
        total += p
    return total


def brute_prefix(y: np.ndarray, seq: tuple[int, ...]) -> float:
    return sum(brute_parsing(y, s, seq[:-1]) * y[s, seq[-1]] for s in range(y.shape[0]))


def _log(p: float) -> float:
    return math.log(p) if p > 0 else -math.inf


def _close(a: float, b: float) -> bool:
    if b == -math.inf:
        return a == -math.inf
    return abs(a - b) <= TOL * max(1.0, abs(b))


@given(grammars(), matrices, st.booleans())
def test_probabilities_match_enumeration(text: str, y: np.ndarray, prior: bool) -> None:
    g = parse_grammar(text, classes=["0", "1", "2"])
    sent = sentences(g)
    n_frames = y.shape[0]
    prefixes: dict[tuple[int, ...], float] = defaultdict(float)
    for s, p in sent.items():
        for n in range(1, len(s) + 1):
            prefixes[s[:n]] += p
    best_any, best_whole = -math.inf, -math.inf
    for seq, p_g in prefixes.items():
        assert abs(math.exp(grammar_prefix_log_prob(g, seq)) - p_g) <= TOL
        if len(seq) > n_frames:
            continue
        weight = p_g if prior else 1.0
        col, pre = prefix_log_probs(g, y, seq, prior=prior)
        parsing = brute_parsing(y, n_frames, seq) * weight
        assert _close(col[-1], _log(parsing)), (seq, col[-1], parsing)
        assert _close(pre, _log(brute_prefix(y, seq) * weight)), seq
        best_any = max(best_any, _log(parsing))
        if seq in sent:
            best_whole = max(best_whole, _log(parsing))
    for complete_only, want in ((False, best_any), (True, best_whole)):
        r = parse(g, y, prior=prior, complete_only=complete_only)
        assert r.log_prob <= want + TOL
        if g.repeat_free:  # the prefix bound is admissible: the search is exact
            assert r.exact
            assert _close(r.log_prob, want), (complete_only, r.log_prob, want)


@given(grammars(), matrices, st.booleans(), st.booleans())
def test_online_equals_offline_each_frame(
    text: str, y: np.ndarray, prior: bool, complete_only: bool
) -> None:
    g = parse_grammar(text, classes=["0", "1", "2"])
    online = OnlineParser(g, prior=prior, complete_only=complete_only)
    for t in range(y.shape[0]):
        s = online.push(y[t])
        r = parse(g, y[: t + 1], prior=prior, complete_only=complete_only)
        assert s.t == t
        assert _close(s.log_prob, r.log_prob) or (not g.repeat_free)
        if g.repeat_free and r.classes:
            assert s.exact
            # the same value; the string too unless two strings tie
            if s.classes != r.classes:
                col, _ = prefix_log_probs(g, y[: t + 1], s.classes, prior=prior)
                assert _close(col[-1], r.log_prob)
            labels, ends = online.labels()
            assert len(labels) == t + 1
            assert ends[-1] == t
