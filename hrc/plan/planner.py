"""The GEP action planner (Edmonds et al. 2019, Algorithm S1), with a livelock guard.

At each step the executed actions ``l`` are a prefix of the action grammar.
For every action ``k`` the grammar allows next, the grammar gives
``p(k | l, G) = p(l k... | G) / p(l... | G)`` (Stolcke prefix probabilities,
``hrc.gep.earley.Column``) and the action model gives ``p(k | haptic state,
last action)``; the planner picks the grammatical action with the highest
product. When ``l`` is a whole sentence, ending is a candidate too, scored
``p(l | G) / p(l... | G)`` times the model's ``<end>`` probability: the end is
explicit, never "nothing better came up".

This is Algorithm S1's prefix search over ``[one-hot(l); p(a_{t+1})]`` with one
change (``seed_prefix_search`` is the seed's version, kept for comparison and
tests): there, the new row may also be explained as the last action going on,
which wins whenever ``p(a_t) > max_k p(k | l, G) p(k)`` - always with a uniform
model, since ``p(k | l, G) <= 1`` - and the robot "does the same action again"
forever (gep-oracle/README.md). Here every step is a new action; on top of
that, guards:

* ``max_repeats``: at most this many identical actions in a row, unless the
  grammar allows nothing else (then the grammar requires the repeat);
* ``max_steps``: a step budget; when spent, the plan ends (``complete`` says
  whether the sentence was whole).

Step 0 uses a uniform vector, as Algorithm S1 (line 5): before any action
there is no post-condition to read.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Final

import numpy as np
import numpy.typing as npt

from hrc.errors import ConfigError
from hrc.gep import Grammar, parse
from hrc.gep.earley import Column
from hrc.plan.haptic_model import ActionModel
from hrc.plan.haptic_spec import END

FloatArray = npt.NDArray[np.float64]

DEFAULT_MAX_STEPS: Final = 32
DEFAULT_MAX_REPEATS: Final = 3
# Reasons a step ends the plan.
REASON_ACTION: Final = "best grammatical action"
REASON_GOAL: Final = "goal: the sentence is complete and ending scores best"
REASON_BUDGET: Final = "step budget spent"
REASON_DEAD_END: Final = "no grammatical continuation"


@dataclass(frozen=True, slots=True)
class Candidate:
    """One option at a step; ``why`` is "" for the chosen one, else why it lost."""

    action: str | None  # None: end the plan
    grammar_prob: float
    model_prob: float
    score: float  # grammar x model, normalised over the options still allowed
    why: str

    def to_json(self) -> dict[str, Any]:
        return {"action": self.action, "grammar_prob": self.grammar_prob,
                "model_prob": self.model_prob, "score": self.score, "why": self.why}


@dataclass(frozen=True, slots=True)
class PlanStep:
    """What ``Planner.next_action`` decided, and why (the explanation record)."""

    index: int
    prefix: tuple[str, ...]  # actions executed before this step
    action: str | None  # None: the plan ends here
    reason: str
    grammar_prob: float
    model_prob: float
    score: float
    alternatives: tuple[Candidate, ...]  # every other option, best first
    complete: bool  # prefix (+ action) is a whole sentence of the grammar
    model: str  # "uniform (step 0)", "haptic", "uniform", ...

    @property
    def end(self) -> bool:
        return self.action is None

    def to_json(self) -> dict[str, Any]:
        return {
            "step": self.index,
            "prefix": list(self.prefix),
            "action": self.action,
            "end": self.end,
            "reason": self.reason,
            "grammar_prob": self.grammar_prob,
            "model_prob": self.model_prob,
            "score": self.score,
            "complete": self.complete,
            "model": self.model,
            "alternatives": [c.to_json() for c in self.alternatives],
        }


def _run_length(prefix: Sequence[str]) -> int:
    n = 0
    for a in reversed(prefix):
        if a != prefix[-1]:
            break
        n += 1
    return n


class Planner:
    """Algorithm S1 over ``grammar`` with ``model`` (module docstring).

    ``next_action(state)`` once per action: the haptic state read after the previous
    action ended (ignored at step 0). ``reset()`` starts a new episode.
    """

    def __init__(
        self,
        grammar: Grammar,
        model: ActionModel,
        *,
        max_steps: int = DEFAULT_MAX_STEPS,
        max_repeats: int = DEFAULT_MAX_REPEATS,
        model_name: str = "",
    ) -> None:
        if max_steps < 1 or max_repeats < 1:
            raise ConfigError("max_steps and max_repeats must be >= 1")
        outputs = tuple(model.outputs)
        missing = [c for c in (*grammar.classes, END) if c not in outputs]
        if missing:
            raise ConfigError(f"the action model has no output for {', '.join(missing)} "
                              f"(its outputs: {', '.join(outputs)})")
        self.grammar = grammar
        self.model = model
        self.max_steps = max_steps
        self.max_repeats = max_repeats
        self.model_name = model_name or type(model).__name__
        self._index = [outputs.index(c) for c in grammar.classes]
        self._end_index = outputs.index(END)
        self.reset()

    def reset(self) -> None:
        self._col = Column.root(self.grammar)
        self._prefix: list[str] = []
        self._steps: list[PlanStep] = []
        self._done = False

    @property
    def prefix(self) -> tuple[str, ...]:
        return tuple(self._prefix)

    @property
    def steps(self) -> tuple[PlanStep, ...]:
        return tuple(self._steps)

    @property
    def done(self) -> bool:
        return self._done

    def _model_probs(self, state: npt.ArrayLike | None) -> tuple[FloatArray, str]:
        n = len(self.model.outputs)
        if not self._prefix or state is None:
            return np.full(n, 1.0 / n), "uniform (step 0)" if not self._prefix else "uniform"
        p = np.asarray(self.model.predict(state, self._prefix[-1]), dtype=np.float64)
        if p.shape != (n,) or not np.all(np.isfinite(p)) or np.any(p < 0):
            raise ConfigError(f"the action model returned {p!r}, not {n} probabilities")
        return p, self.model_name

    def next_action(self, state: npt.ArrayLike | None = None) -> PlanStep:
        """The next action (or the end) given the robot's haptic state now."""
        if self._done:
            return self._steps[-1]
        col, g = self._col, self.grammar
        nxt = col.next_terminals()
        grammar_p: dict[int | None, float] = {
            k: math.exp(lp - col.log_prefix) for k, lp in sorted(nxt.items())
        }
        if col.complete:
            grammar_p[None] = math.exp(col.log_sentence - col.log_prefix)
        if len(self._prefix) >= self.max_steps:
            return self._finish(REASON_BUDGET, grammar_p.get(None, 0.0), 1.0, 1.0, alts=(),
                                model_name="")
        if not grammar_p:
            return self._finish(REASON_DEAD_END, 0.0, 1.0, 1.0, alts=(), model_name="")
        probs, model_name = self._model_probs(state)
        model_p = {k: float(probs[self._index[k]] if k is not None else probs[self._end_index])
                   for k in grammar_p}
        capped: set[int | None] = set()
        if self._prefix and _run_length(self._prefix) >= self.max_repeats:
            last = g.classes.index(self._prefix[-1])
            if last in grammar_p and len(grammar_p) > 1:  # else the grammar requires it
                capped.add(last)
        allowed = [k for k in grammar_p if k not in capped]
        raw = {k: grammar_p[k] * model_p[k] for k in allowed}
        total = sum(raw.values())
        if total <= 0.0:  # the model rules out every grammatical option: the grammar decides
            raw = {k: grammar_p[k] for k in allowed}
            total = sum(raw.values())
            model_name += " (all zero: grammar alone)"
        score = {k: v / total for k, v in raw.items()}
        # best score, then grammar, then class order: deterministic on ties
        ranked = sorted(allowed, key=lambda k: (-score[k], -grammar_p[k], -1 if k is None else k))
        best = ranked[0]
        alts = [Candidate(self._name(k), grammar_p[k], model_p[k], score[k], "lower score")
                for k in ranked[1:]]
        alts += [Candidate(self._name(k), grammar_p[k], model_p[k], 0.0,
                           f"repeat cap: {self.max_repeats} in a row") for k in capped]
        if best is None:
            return self._finish(REASON_GOAL, grammar_p[None], model_p[None], score[None],
                                alts=tuple(alts), model_name=model_name)
        name = g.classes[best]
        scanned = col.scan(best)
        assert scanned is not None  # best came from next_terminals
        step = PlanStep(len(self._steps), self.prefix, name, REASON_ACTION, grammar_p[best],
                        model_p[best], score[best], tuple(alts), scanned.complete, model_name)
        self._col = scanned
        self._prefix.append(name)
        self._steps.append(step)
        return step

    def _name(self, k: int | None) -> str | None:
        return None if k is None else self.grammar.classes[k]

    def _finish(self, reason: str, gp: float, mp: float, score: float, *,
                alts: tuple[Candidate, ...], model_name: str) -> PlanStep:
        step = PlanStep(len(self._steps), self.prefix, None, reason, gp, mp, score, alts,
                        self._col.complete, model_name)
        self._steps.append(step)
        self._done = True
        return step


def seed_prefix_search(grammar: Grammar, executed: Sequence[str],
                       probs: npt.ArrayLike) -> tuple[str, ...]:
    """Algorithm S1 lines 10-11 as the seed runs them: the GEP's best prefix (with the
    grammar prior, any prefix may end) over ``[one-hot(executed); probs]``.

    Its last symbol is the seed's next action; when the result is ``executed``
    itself, the new row was explained as the last action going on: "the same action
    again". Kept to show (and test) the livelock the planner avoids."""
    n = grammar.n_classes
    rows = np.zeros((len(executed) + 1, n))
    for i, a in enumerate(executed):
        rows[i, grammar.class_index(a)] = 1.0
    rows[-1] = np.asarray(probs, dtype=np.float64)
    result = parse(grammar, rows, prior=True, complete_only=False)
    return result.sentence
