"""What an evaluation measures, as plain data: frames, gestures, triggers, goals.

Definitions (docs/training.md):

* frame accuracy: argmax of the model's probabilities against the label, every frame;
* a gesture is a maximal run of frames with one non-rest label; its onset is
  the first labelled frame. It is *detected* when the first trigger inside
  ``[onset, end + grace_s)`` names it (latency = trigger time - onset); a first
  trigger naming another gesture is a *wrong* detection; later triggers of the
  same gesture inside the window are *repeats* (the daemon would be running the
  response by then and not trigger);
* a trigger outside every gesture window is a *false trigger*; the rate is per
  minute of rest-labelled time.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from hrc.learn.history import TrainingHistory

#: The issue's goals on held-out synthetic demonstrations.
GOAL_FRAME_ACCURACY = 0.97
GOAL_MEDIAN_LATENCY_S = 0.3


@dataclass(frozen=True, slots=True)
class GestureEvent:
    sequence: str
    gesture: str
    onset_s: float
    end_s: float
    detected_s: float | None = None
    detected_as: str | None = None

    @property
    def detected(self) -> bool:
        return self.detected_as == self.gesture

    @property
    def latency_s(self) -> float | None:
        return None if self.detected_s is None else self.detected_s - self.onset_s


@dataclass(frozen=True, slots=True)
class Trigger:
    sequence: str
    t_s: float
    gesture: str
    kind: str  # "detection", "wrong", "repeat", "false"


@dataclass(frozen=True, slots=True)
class Goal:
    name: str
    value: float
    target: str
    passed: bool


@dataclass(frozen=True, slots=True)
class EvalReport:
    model: str
    classes: tuple[str, ...]
    n_sequences: int
    n_frames: int
    frame_accuracy: float
    #: confusion[true][predicted], frame counts.
    confusion: tuple[tuple[int, ...], ...]
    gestures: tuple[GestureEvent, ...]
    triggers: tuple[Trigger, ...]
    rest_s: float
    decision: dict[str, Any]
    grace_s: float
    history: TrainingHistory | None = None
    resets: int = 0
    goals: tuple[Goal, ...] = field(default=())

    def false_triggers(self) -> list[Trigger]:
        return [t for t in self.triggers if t.kind == "false"]

    @property
    def false_triggers_per_min(self) -> float:
        n = len(self.false_triggers())
        return n / (self.rest_s / 60.0) if self.rest_s > 0 else (math.inf if n else 0.0)

    def latencies(self, gesture: str | None = None) -> list[float]:
        return [
            e.latency_s
            for e in self.gestures
            if e.detected and e.latency_s is not None and gesture in (None, e.gesture)
        ]

    def per_class_recall(self) -> dict[str, float]:
        out = {}
        for i, c in enumerate(self.classes):
            row = self.confusion[i]
            out[c] = row[i] / sum(row) if sum(row) else math.nan
        return out


def confusion_matrix(
    true: npt.NDArray[np.int64], pred: npt.NDArray[np.int64], n: int
) -> npt.NDArray[np.int64]:
    m = np.zeros((n, n), dtype=np.int64)
    np.add.at(m, (true, pred), 1)
    return m


def gesture_runs(labels: Sequence[str], rest: str) -> list[tuple[str, int, int]]:
    """Maximal runs ``(gesture, first, last + 1)`` of one non-rest label."""
    runs: list[tuple[str, int, int]] = []
    start = 0
    for k in range(1, len(labels) + 1):
        if k == len(labels) or labels[k] != labels[start]:
            if labels[start] != rest:
                runs.append((labels[start], start, k))
            start = k
    return runs


def median(values: Sequence[float]) -> float:
    return float(np.median(values)) if values else math.nan


def goals(report: EvalReport) -> tuple[Goal, ...]:
    lat = report.latencies()
    n_det = sum(e.detected for e in report.gestures)
    n_false = len(report.false_triggers())
    return (
        Goal(
            "frame accuracy",
            report.frame_accuracy,
            f">= {GOAL_FRAME_ACCURACY:.0%}",
            report.frame_accuracy >= GOAL_FRAME_ACCURACY,
        ),
        Goal(
            "gestures detected",
            float(n_det),
            f"all {len(report.gestures)}",
            n_det == len(report.gestures) and len(report.gestures) > 0,
        ),
        Goal("false triggers", float(n_false), "0", n_false == 0),
        Goal(
            "median detection latency (s)",
            median(lat),
            f"< {GOAL_MEDIAN_LATENCY_S * 1e3:.0f} ms",
            bool(lat) and median(lat) < GOAL_MEDIAN_LATENCY_S,
        ),
    )
