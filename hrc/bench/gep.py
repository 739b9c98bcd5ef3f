"""GEP per-frame cost: our online parser vs re-parsing from scratch each frame.

A synthetic 3-class stream (stand / wave / grab segments of 20-60 frames, the
true class at ~0.7 and noise elsewhere) goes through the shipped gesture grammar.
For each stream length T, every frame is pushed into :class:`OnlineParser`; the
references' way (a fresh best-first parse of frames 0..t, any prefix may end) is
timed on the last ``baseline_frames`` frames only, where its cost is that of T.
Both use the grammar prior and the same node budget.
"""

from __future__ import annotations

import json
import platform
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np
import numpy.typing as npt

from hrc.bench.stats import summary
from hrc.gep import OnlineParser, builtin_grammar, parse, parse_grammar
from hrc.gep.grammar import Grammar


@dataclass(frozen=True, slots=True)
class Row:
    frames: int
    online_p50_us: float
    online_p99_us: float
    online_max_us: float
    online_last_p50_us: float  # the same last frames the baseline is timed on
    scratch_p50_us: float
    scratch_p99_us: float
    scratch_max_us: float
    ratio: float  # scratch p50 / online p50 over the last frames
    same_best: bool  # both found the same best prefix on every timed frame
    exact: bool  # the online search was never cut by a budget
    nodes: int
    sentence_len: int


@dataclass(frozen=True, slots=True)
class GepReport:
    grammar: str
    max_nodes: int
    baseline_frames: int
    rows: tuple[Row, ...]
    versions: dict[str, str]


def gesture_stream(
    n_frames: int, grammar: Grammar, seed: int = 0, peak: float = 0.7
) -> npt.NDArray[np.float64]:
    """T x 3 probabilities for a stand (act stand)* sequence, segments 20-60 frames."""
    rng = np.random.default_rng(seed)
    stand, wave, grab = (grammar.class_index(n) for n in ("stand", "wave", "grab"))
    labels: list[int] = []
    cls = stand
    while len(labels) < n_frames:
        labels += [cls] * int(rng.integers(20, 61))
        cls = (wave if rng.random() < 0.4 else grab) if cls == stand else stand
    noise = rng.dirichlet(np.ones(3), size=n_frames) * (1.0 - peak)
    probs = noise
    probs[np.arange(n_frames), labels[:n_frames]] += peak
    return probs


def run(
    frames: Sequence[int] = (100, 1000, 10000),
    *,
    baseline_frames: int = 20,
    max_nodes: int = 2048,
    seed: int = 0,
) -> GepReport:
    grammar = parse_grammar(builtin_grammar("gestures"), source="gestures.pcfg")
    rows = []
    for n in frames:
        probs = gesture_stream(n, grammar, seed)
        online = OnlineParser(grammar, prior=True, max_nodes=max_nodes)
        costs: list[float] = []
        exact = True
        bests = []
        state = None
        for t in range(n):
            t0 = time.perf_counter()
            state = online.push(probs[t])
            costs.append((time.perf_counter() - t0) * 1e6)
            exact &= state.exact
            bests.append(state.classes)
        scratch: list[float] = []
        same = True
        for t in range(max(0, n - baseline_frames), n):
            t0 = time.perf_counter()
            res = parse(grammar, probs[: t + 1], prior=True, complete_only=False,
                        max_nodes=max_nodes)
            scratch.append((time.perf_counter() - t0) * 1e6)
            same &= res.classes == bests[t]
        on, last, sc = summary(costs), summary(costs[-len(scratch):]), summary(scratch)
        rows.append(Row(
            frames=n,
            online_p50_us=on["p50"], online_p99_us=on["p99"], online_max_us=on["max"],
            online_last_p50_us=last["p50"],
            scratch_p50_us=sc["p50"], scratch_p99_us=sc["p99"], scratch_max_us=sc["max"],
            ratio=sc["p50"] / last["p50"] if last["p50"] > 0 else float("nan"),
            same_best=same, exact=exact,
            nodes=state.nodes if state else 0,
            sentence_len=len(state.classes) if state else 0,
        ))
    return GepReport(
        grammar="hrc/grammars/gestures.pcfg",
        max_nodes=max_nodes,
        baseline_frames=baseline_frames,
        rows=tuple(rows),
        versions={"python": platform.python_version(), "numpy": np.__version__},
    )


def format_table(report: GepReport) -> str:
    lines = [
        (
            f"GEP per-frame cost, {report.grammar}, prior on, node budget {report.max_nodes}; "
            f"from scratch timed on the last {report.baseline_frames} frames"
        ),
        (
            f"{'T':>6} {'online p50':>10} {'p99':>8} {'max':>8} {'last p50':>9} "
            f"{'scratch p50':>11} {'p99':>9} {'max':>9} {'ratio':>7} {'same':>5} {'exact':>5} "
            f"{'nodes':>6} {'|l|':>4}"
        ),
    ]
    for r in report.rows:
        lines.append(
            f"{r.frames:6d} {r.online_p50_us:10.1f} {r.online_p99_us:8.1f} {r.online_max_us:8.1f} "
            f"{r.online_last_p50_us:9.1f} {r.scratch_p50_us:11.1f} {r.scratch_p99_us:9.1f} "
            f"{r.scratch_max_us:9.1f} {r.ratio:7.1f} {r.same_best!s:>5} {r.exact!s:>5} "
            f"{r.nodes:6d} {r.sentence_len:4d}"
        )
    versions = ", ".join(f"{k} {v}" for k, v in report.versions.items())
    lines.append(f"times in microseconds; {versions}")
    return "\n".join(lines)


def to_json(report: GepReport) -> str:
    return json.dumps(asdict(report), indent=2)
