"""When recognised intent becomes a robot response, decoded with a task grammar (GEP).

The same interface as :class:`~hrc.robot.intent.decision.DecisionPolicy`
(``feed(t_s, probs, *, response_running) -> Decision | None``, ``reset()``,
``counters``, ``config``), so the daemon and the evaluation pick either by
configuration (``[intent] decoder = "gep"``; docs/gep.md, "In the robot daemon").

Per step the LSTM's frame probabilities go to an :class:`~hrc.gep.OnlineParser`
(prior on, any prefix may end). The *grammar posterior* of the current frame,
``q[k]`` = the summed p(l, t) of every kept prefix ending in class k, normalised,
is what commits: it weighs each class by every parse that explains the frames so
far, so a class the grammar cannot reach here (grab straight after wave, with no
stand between) gets no mass however high the LSTM's own probability is, and a
parse that splits one long gesture into two (a one-frame stand inside a grab)
changes nothing, because both parses end in the same class.

Rules:

* a non-rest class is a candidate while ``q`` is at least ``commit_prob``; it
  commits once it has stayed so for ``min_time_s`` (any other frame, or a gap,
  restarts the hold);
* one response per gesture *episode*: after a commit the episode stays open
  until the rest class has held ``q >= commit_prob`` for ``min_time_s`` (the
  stand the grammar puts between two gestures); a candidate while another
  episode is open is suppressed (``suppressed_open``);
* stale input (``t_s`` more than ``max_gap_s`` after the previous sample, or going
  backwards) resets the parse and the hold: no trigger on the frames before it;
* no trigger while a response runs, nor within ``refractory_s`` of the last
  trigger; a hold seen while blocked is discarded (as the threshold policy).

Bounded cost in a daemon that runs for days: the parser's tree is capped
(``max_nodes``, ``max_expansions`` per frame) and its frame history is dropped at
safe points: after ``reset_rest_s`` of certain rest (the parse restarts on the
stand the person is in, which every sentence begins with), and, should the rest
never come, after ``max_frames`` frames (``forced_resets``; an open episode
stays open across it, so it cannot cause a second trigger).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, Protocol

import numpy as np
import numpy.typing as npt

from hrc.errors import ConfigError
from hrc.gep import Grammar, OnlineParser, ParseState, builtin_grammar, load_grammar, parse_grammar
from hrc.gep.earley import Column
from hrc.robot.intent.decision import Decision, DecisionCounters, DecisionPolicy
from hrc.robot.intent.model_spec import THESIS_CLASSES

#: The grammar used when ``[intent] grammar = ""``.
BUILTIN_GRAMMAR = "gestures"
DecoderKind = Literal["threshold", "gep"]


class _Counters(Protocol):
    def as_dict(self) -> dict[str, int]: ...


class IntentDecoder(Protocol):
    """What the daemon and the evaluation call: DecisionPolicy or GepDecoder."""

    @property
    def counters(self) -> _Counters: ...

    def reset(self) -> None: ...

    def feed(
        self,
        t_s: float,
        probs: Sequence[float] | npt.NDArray[np.floating],
        *,
        response_running: bool = False,
        trusted: bool = True,
    ) -> Decision | None: ...


@dataclass(frozen=True, slots=True)
class GepConfig:
    commit_prob: float = 0.8
    min_time_s: float = 0.06
    refractory_s: float = 1.0
    classes: tuple[str, ...] = THESIS_CLASSES
    rest_class: str = "stand"
    max_gap_s: float = 0.1
    #: Certain rest this long = a safe point: the parse restarts.
    reset_rest_s: float = 1.5
    #: Frames after which the parse restarts even without a safe point.
    max_frames: int = 4096
    max_nodes: int = 256
    max_expansions: int = 16
    #: Where the grammar came from ("" = the bundled gestures grammar).
    grammar: str = ""

    def __post_init__(self) -> None:
        if not 0.5 <= self.commit_prob < 1.0:
            raise ConfigError(f"must be in [0.5, 1), got {self.commit_prob}", key="commit_prob")
        for key in ("min_time_s", "refractory_s", "max_gap_s", "reset_rest_s"):
            v = getattr(self, key)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"must be finite and >= 0, got {v}", key=key)
        if self.max_gap_s <= 0:
            raise ConfigError("must be > 0", key="max_gap_s")
        if self.max_frames < 16:
            raise ConfigError(f"must be >= 16, got {self.max_frames}", key="max_frames")
        if self.max_nodes < 8 or self.max_expansions < 1:
            raise ConfigError("max_nodes must be >= 8 and max_expansions >= 1", key="max_nodes")
        if len(set(self.classes)) != len(self.classes) or len(self.classes) < 2:
            raise ConfigError(f"need >= 2 distinct classes, got {self.classes}", key="classes")
        if self.rest_class not in self.classes:
            raise ConfigError(f"{self.rest_class!r} is not one of {self.classes}", key="rest_class")


@dataclass(slots=True)
class GepCounters(DecisionCounters):
    """The threshold policy's counters and the parser's own."""

    #: A gesture candidate while another gesture's episode had not ended with a stand.
    suppressed_open: int = 0
    #: Parse restarts at safe points (certain rest) and forced ones (max_frames).
    resets: int = 0
    forced_resets: int = 0
    #: Frames on which a budget cut the search (the parse is then not proven best).
    inexact: int = 0


def grammar_for(path: str, classes: Sequence[str]) -> Grammar:
    """The task grammar at ``path`` ("" = bundled), its terminals mapped to ``classes``
    (the model's order); ``ConfigError`` when it names a class the model lacks."""
    if path:
        return load_grammar(path, classes=classes)
    return parse_grammar(
        builtin_grammar(BUILTIN_GRAMMAR), classes=classes, source=f"builtin:{BUILTIN_GRAMMAR}"
    )


def allowed_after(grammar: Grammar, prefix: Sequence[int]) -> set[int]:
    """Classes the grammar lets follow ``prefix`` (empty when it is no prefix)."""
    col: Column | None = Column.root(grammar)
    for k in prefix:
        col = col.scan(k) if col is not None else None
    return set() if col is None else set(col.next_terminals())


class GepDecoder:
    """Grammar-decoded, episode-aware trigger over per-step class probabilities."""

    def __init__(
        self,
        grammar: Grammar | None = None,
        *,
        commit_prob: float = 0.8,
        min_time_s: float = 0.06,
        refractory_s: float = 1.0,
        classes: tuple[str, ...] = THESIS_CLASSES,
        rest_class: str = "stand",
        max_gap_s: float = 0.1,
        reset_rest_s: float = 1.5,
        max_frames: int = 4096,
        max_nodes: int = 256,
        max_expansions: int = 16,
        grammar_path: str = "",
    ) -> None:
        self.config = GepConfig(
            commit_prob=commit_prob,
            min_time_s=min_time_s,
            refractory_s=refractory_s,
            classes=tuple(classes),
            rest_class=rest_class,
            max_gap_s=max_gap_s,
            reset_rest_s=reset_rest_s,
            max_frames=max_frames,
            max_nodes=max_nodes,
            max_expansions=max_expansions,
            grammar=grammar_path,
        )
        g = grammar if grammar is not None else grammar_for(grammar_path, classes)
        if g.classes != self.config.classes:
            raise ConfigError(
                f"grammar classes {list(g.classes)} differ from the model's "
                f"{list(self.config.classes)}",
                key="grammar",
            )
        self.grammar = g
        self.parser = OnlineParser(
            g, prior=True, max_nodes=max_nodes, max_expansions=max_expansions
        )
        self._rest = self.config.classes.index(rest_class)
        self.counters = GepCounters()
        #: The parse after the last step and the grammar posterior of its frame.
        self.state: ParseState | None = None
        self.posterior: tuple[float, ...] = ()
        self._last_t: float | None = None
        self._last_trigger: float | None = None
        self._candidate = -1
        self._since = 0.0
        self._open = -1  # the class whose episode has not ended yet (-1: none)
        self._rest_since: float | None = None

    def reset(self) -> None:
        """Forget the parse and the hold (new session, gap); the refractory period
        still applies, and so does an open episode (no second trigger for it)."""
        self.parser.reset()
        self.state = None
        self.posterior = ()
        self._last_t = None
        self._candidate = -1
        self._rest_since = None

    def _restart(self, *, forced: bool) -> None:
        self.parser.reset()
        if forced:
            self.counters.forced_resets += 1
        else:
            self.counters.resets += 1

    def _grammar_posterior(self) -> npt.NDArray[np.float64]:
        lp = self.parser.class_log_probs()
        top = float(np.max(lp))
        if not math.isfinite(top):
            # Nothing fits (a frame with zero probability everywhere the grammar
            # allows): no evidence for any class, so nothing may commit.
            return np.zeros(len(lp))
        q = np.exp(lp - top)
        out: npt.NDArray[np.float64] = q / q.sum()
        return out

    def _track_rest(self, t_s: float, q: npt.NDArray[np.float64]) -> None:
        cfg = self.config
        if q[self._rest] < cfg.commit_prob:
            self._rest_since = None
            return
        if self._rest_since is None:
            self._rest_since = t_s
        held = t_s - self._rest_since
        if self._open >= 0 and held >= cfg.min_time_s:
            self._open = -1  # the stand that ends the episode
        if held >= cfg.reset_rest_s and self.parser.frames > 1:
            self._restart(forced=False)
            self._rest_since = t_s

    def feed(
        self,
        t_s: float,
        probs: Sequence[float] | npt.NDArray[np.floating],
        *,
        response_running: bool = False,
        trusted: bool = True,
    ) -> Decision | None:
        """One step; a ``Decision`` when a gesture commits, else None. The parse
        follows untrusted steps too, but they never commit (``hrc.robot.intent.trust``)."""
        cfg = self.config
        if len(probs) != len(cfg.classes):
            raise ValueError(f"got {len(probs)} probabilities for {len(cfg.classes)} classes")
        self.counters.steps += 1
        last, self._last_t = self._last_t, t_s
        if last is not None and not (0.0 <= t_s - last <= cfg.max_gap_s):
            # Stale input: the frames before the gap do not describe the hand now.
            self.counters.gaps += 1
            self.parser.reset()
            self._candidate = -1
            self._rest_since = None
        if self.parser.frames >= cfg.max_frames:
            self._restart(forced=True)
        state = self.parser.push(np.asarray(probs, dtype=np.float64))
        if not state.exact:
            self.counters.inexact += 1
        q = self._grammar_posterior()
        self.state, self.posterior = state, tuple(float(v) for v in q)
        self._track_rest(t_s, q)
        if not trusted:
            self.counters.untrusted += 1
            self._candidate = -1
            return None

        best, best_q = -1, cfg.commit_prob
        for k in range(len(cfg.classes)):
            if k != self._rest and q[k] >= best_q:
                best, best_q = k, float(q[k])
        if best < 0:
            self._candidate = -1
            return None
        if best != self._candidate:
            self._candidate, self._since = best, t_s
        held = t_s - self._since
        if held < cfg.min_time_s:
            return None
        if self._open >= 0:
            if self._open != best:
                self.counters.suppressed_open += 1
            self._candidate = -1
            return None
        if response_running:
            self.counters.suppressed_running += 1
            self._candidate = -1
            return None
        if self._last_trigger is not None and t_s - self._last_trigger < cfg.refractory_s:
            self.counters.suppressed_refractory += 1
            self._candidate = -1
            return None
        self._last_trigger = t_s
        self._candidate = -1
        self._open = best
        self.counters.triggers += 1
        gesture = cfg.classes[best]
        parse = " ".join(state.prefix) or "-"
        return Decision(
            gesture=gesture,
            t_s=t_s,
            probs=tuple(float(p) for p in probs),
            reason=(
                f"parse [{parse}]: p({gesture} | frames, grammar) = {best_q:.3f} >= "
                f"{cfg.commit_prob:g} for {held * 1e3:.0f} ms"
            ),
        )


def make_decoder(
    kind: DecoderKind,
    *,
    threshold: float,
    min_time_s: float,
    refractory_s: float,
    classes: tuple[str, ...],
    max_gap_s: float,
    rest_class: str = "stand",
    grammar: str = "",
    commit_prob: float = 0.8,
    reset_rest_s: float = 1.5,
    max_frames: int = 4096,
) -> DecisionPolicy | GepDecoder:
    """The decoder ``[intent] decoder`` names, with the shared keys applied to either."""
    if kind == "threshold":
        return DecisionPolicy(
            threshold,
            min_time_s=min_time_s,
            refractory_s=refractory_s,
            classes=classes,
            rest_class=rest_class,
            max_gap_s=max_gap_s,
        )
    if kind == "gep":
        return GepDecoder(
            commit_prob=commit_prob,
            min_time_s=min_time_s,
            refractory_s=refractory_s,
            classes=classes,
            rest_class=rest_class,
            max_gap_s=max_gap_s,
            reset_rest_s=reset_rest_s,
            max_frames=max_frames,
            grammar_path=grammar,
        )
    raise ConfigError(f"unknown decoder {kind!r} (threshold or gep)", key="decoder")
