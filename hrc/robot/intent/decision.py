"""When recognised intent becomes a robot response.

Replaces the thesis trigger ``float(f"{p:.2%}".strip('%')) > 0.9``, which
compares a percentage (e.g. 1.5 for 1.5 %) with 0.9 and so fires at about 1 %
confidence, on a single sample, with no debounce.

Rules, per step ``feed(t_s, probs, response_running=...)``:

* a non-rest class is a candidate while its probability is strictly above
  ``threshold``; it triggers once it has stayed above for ``min_time_s``
  (held continuously: any sample below, another class, or a gap restarts it);
* a gap (``t_s`` more than ``max_gap_s`` after the previous sample, or going
  backwards) means stale input: the hold timer restarts;
* no trigger while a response runs, nor within ``refractory_s`` of the last
  trigger; a hold seen while blocked is discarded, so intent must be shown
  again for ``min_time_s`` once the block ends.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from hrc.errors import ConfigError
from hrc.robot.intent.model_spec import THESIS_CLASSES


@dataclass(frozen=True, slots=True)
class DecisionConfig:
    threshold: float = 0.9
    min_time_s: float = 0.06
    refractory_s: float = 1.0
    classes: tuple[str, ...] = THESIS_CLASSES
    rest_class: str = "stand"
    max_gap_s: float = 0.1

    def __post_init__(self) -> None:
        if not 0.0 < self.threshold < 1.0:
            raise ConfigError(f"must be in (0, 1), got {self.threshold}", key="threshold")
        for key in ("min_time_s", "refractory_s", "max_gap_s"):
            v = getattr(self, key)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"must be finite and >= 0, got {v}", key=key)
        if self.max_gap_s <= 0:
            raise ConfigError("must be > 0", key="max_gap_s")
        if len(set(self.classes)) != len(self.classes) or len(self.classes) < 2:
            raise ConfigError(f"need >= 2 distinct classes, got {self.classes}", key="classes")
        if self.rest_class not in self.classes:
            raise ConfigError(f"{self.rest_class!r} is not one of {self.classes}", key="rest_class")


@dataclass(frozen=True, slots=True)
class Decision:
    """A trigger: which gesture, when, the probabilities then, and why."""

    gesture: str
    t_s: float
    probs: tuple[float, ...]
    reason: str


@dataclass(slots=True)
class DecisionCounters:
    steps: int = 0
    triggers: int = 0
    gaps: int = 0
    suppressed_running: int = 0
    suppressed_refractory: int = 0
    #: Steps on held or missing hand data (no trigger; the hold restarts).
    untrusted: int = 0

    def as_dict(self) -> dict[str, int]:
        return dataclasses.asdict(self)


class DecisionPolicy:
    """Debounced, refractory, response-aware trigger over per-step probabilities."""

    def __init__(
        self,
        threshold: float = 0.9,
        *,
        min_time_s: float = 0.06,
        refractory_s: float = 1.0,
        classes: tuple[str, ...] = THESIS_CLASSES,
        rest_class: str = "stand",
        max_gap_s: float = 0.1,
    ) -> None:
        self.config = DecisionConfig(
            threshold=threshold,
            min_time_s=min_time_s,
            refractory_s=refractory_s,
            classes=tuple(classes),
            rest_class=rest_class,
            max_gap_s=max_gap_s,
        )
        self._rest = self.config.classes.index(rest_class)
        self.counters = DecisionCounters()
        self._last_t: float | None = None
        self._last_trigger: float | None = None
        self._candidate = -1
        self._since = 0.0

    def reset(self) -> None:
        """Forget the hold (new session); the refractory period still applies."""
        self._last_t = None
        self._candidate = -1

    def feed(
        self,
        t_s: float,
        probs: Sequence[float] | npt.NDArray[np.floating],
        *,
        response_running: bool = False,
        trusted: bool = True,
    ) -> Decision | None:
        """One step; a ``Decision`` when a gesture triggers, else None. An untrusted
        step (held or missing hand data, ``hrc.robot.intent.trust``) never triggers
        and restarts the hold."""
        cfg = self.config
        if len(probs) != len(cfg.classes):
            raise ValueError(f"got {len(probs)} probabilities for {len(cfg.classes)} classes")
        self.counters.steps += 1
        last, self._last_t = self._last_t, t_s
        if last is not None and not (0.0 <= t_s - last <= cfg.max_gap_s):
            self.counters.gaps += 1
            self._candidate = -1
        if not trusted:
            self.counters.untrusted += 1
            self._candidate = -1
            return None

        best, best_p = -1, cfg.threshold
        for k in range(len(cfg.classes)):
            p = float(probs[k])
            if k != self._rest and p > best_p:
                best, best_p = k, p
        if best < 0:
            self._candidate = -1
            return None
        if best != self._candidate:
            self._candidate, self._since = best, t_s
        held = t_s - self._since
        if held < cfg.min_time_s:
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
        self.counters.triggers += 1
        gesture = cfg.classes[best]
        return Decision(
            gesture=gesture,
            t_s=t_s,
            probs=tuple(float(p) for p in probs),
            reason=f"p({gesture}) > {cfg.threshold:g} for {held * 1e3:.0f} ms",
        )
