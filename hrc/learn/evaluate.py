"""Evaluate an exported intent model the way the robot daemon runs it (docs/training.md).

Per frame, the daemon's own code path: ``FeatureBuilder.build`` (normalisation
from the model's metadata, dt from the glove times), ``IntentModel.step``
(onnxruntime, state carried) and ``DecisionPolicy.feed``. Each demonstration is
a session: features, model and policy start fresh; a jump in the glove time
beyond ``max_gap_s`` resets them, as the daemon does after a gap. No arm runs,
so ``response_running`` is always False: every trigger is counted.
No torch here: this runs wherever the daemon runs.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from hrc.errors import ConfigError
from hrc.learn.history import TrainingHistory
from hrc.learn.metrics import (
    EvalReport,
    GestureEvent,
    Trigger,
    confusion_matrix,
    gesture_runs,
    goals,
)
from hrc.learn.report import write_report
from hrc.learn.sequences import LabelledSequence, encode_labels
from hrc.robot.intent.decision import DecisionConfig
from hrc.robot.intent.features import DT_INDEX, N_POSITIONS, FeatureBuilder
from hrc.robot.intent.gep_decoder import DecoderKind, GepConfig, IntentDecoder, make_decoder
from hrc.robot.intent.onnx_model import IntentModel

__all__ = ["EvalReport", "evaluate", "write_report"]
#: A trigger this long after a gesture's last labelled frame still belongs to it
#: (the model sees the end of a gesture a little late).
GRACE_S = 0.5


def _policy(cfg: DecisionConfig, kind: DecoderKind, gep: GepConfig) -> IntentDecoder:
    """The daemon's decoder: the shared keys from ``cfg``, the grammar's from ``gep``."""
    return make_decoder(
        kind,
        threshold=cfg.threshold,
        min_time_s=cfg.min_time_s,
        refractory_s=cfg.refractory_s,
        classes=cfg.classes,
        rest_class=cfg.rest_class,
        max_gap_s=cfg.max_gap_s,
        grammar=gep.grammar,
        commit_prob=gep.commit_prob,
        reset_rest_s=gep.reset_rest_s,
        max_frames=gep.max_frames,
    )


def evaluate(
    model_path: str | Path,
    sequences: Sequence[LabelledSequence],
    decision_config: DecisionConfig | None = None,
    *,
    grace_s: float = GRACE_S,
    decoder: DecoderKind = "threshold",
    gep: GepConfig | None = None,
) -> EvalReport:
    """Run every sequence through the model and ``decoder`` (the threshold policy,
    or the GEP decoder with ``gep``'s grammar keys); the report with its goals."""
    model = IntentModel.load(model_path)
    spec = model.spec
    cfg = decision_config or DecisionConfig(threshold=spec.threshold, classes=spec.classes)
    if cfg.classes != spec.classes:
        raise ConfigError(
            f"decision classes {list(cfg.classes)} differ from the model's {list(spec.classes)}",
            key="classes",
        )
    if not sequences:
        raise ConfigError("no sequences to evaluate")
    gep_cfg = gep or GepConfig(classes=spec.classes)
    n_cls = len(spec.classes)
    confusion = np.zeros((n_cls, n_cls), dtype=np.int64)
    events: list[GestureEvent] = []
    triggers: list[Trigger] = []
    rest_s, resets = 0.0, 0
    for seq in sequences:
        truth = encode_labels(seq.labels, spec.classes, source=seq.name)
        features = FeatureBuilder(spec.mean_array(), spec.std_array())
        policy = _policy(cfg, decoder, gep_cfg)
        model.reset()
        pred = np.empty(len(seq), dtype=np.int64)
        fired: list[tuple[float, str]] = []
        t_prev: float | None = None
        for k in range(len(seq)):
            t = float(seq.t_s[k])
            if t_prev is not None and not 0.0 <= t - t_prev <= cfg.max_gap_s:
                # The daemon's gap rule: the state no longer describes the hand.
                features.reset()
                model.reset()
                policy.reset()
                resets += 1
            elif t_prev is not None and truth[k] == spec.classes.index(cfg.rest_class):
                rest_s += t - t_prev
            t_prev = t
            row = seq.features[k]
            x = features.build(row[:N_POSITIONS], row[N_POSITIONS:DT_INDEX], round(t * 1e9))
            probs = model.step(x)
            pred[k] = int(np.argmax(probs))
            d = policy.feed(t, probs, trusted=seq.trusted is None or bool(seq.trusted[k]))
            if d is not None:
                fired.append((d.t_s, d.gesture))
        confusion += confusion_matrix(truth, pred, n_cls)
        seq_events, seq_triggers = _attribute(seq, fired, cfg.rest_class, grace_s)
        events += seq_events
        triggers += seq_triggers
    n_frames = int(confusion.sum())
    history = TrainingHistory.load(model_path)
    report = EvalReport(
        model=str(model_path),
        classes=spec.classes,
        n_sequences=len(sequences),
        n_frames=n_frames,
        frame_accuracy=float(np.trace(confusion)) / n_frames,
        confusion=tuple(tuple(int(v) for v in row) for row in confusion),
        gestures=tuple(events),
        triggers=tuple(triggers),
        rest_s=rest_s,
        decision=dataclasses.asdict(cfg) | {"decoder": decoder} | _gep_keys(decoder, gep_cfg),
        grace_s=grace_s,
        history=history,
        resets=resets,
    )
    return dataclasses.replace(report, goals=goals(report))


def _gep_keys(decoder: DecoderKind, gep: GepConfig) -> dict[str, object]:
    if decoder != "gep":
        return {}
    keys = ("grammar", "commit_prob", "reset_rest_s", "max_frames", "max_nodes", "max_expansions")
    return {k: getattr(gep, k) for k in keys}


def _attribute(
    seq: LabelledSequence, fired: list[tuple[float, str]], rest: str, grace_s: float
) -> tuple[list[GestureEvent], list[Trigger]]:
    """Match the triggers of one sequence to its labelled gestures (metrics docstring)."""
    runs = gesture_runs(seq.labels, rest)
    windows = [(g, float(seq.t_s[a]), float(seq.t_s[b - 1])) for g, a, b in runs]
    first: list[tuple[float, str] | None] = [None] * len(runs)
    triggers: list[Trigger] = []
    for t, g in fired:
        inside = [i for i, (_, on, end) in enumerate(windows) if on <= t < end + grace_s]
        if not inside:
            triggers.append(Trigger(seq.name, t, g, "false"))
            continue
        i = inside[0]
        if first[i] is None:
            first[i] = (t, g)
            kind = "detection" if g == windows[i][0] else "wrong"
        else:
            kind = "repeat" if g == windows[i][0] else "wrong"
        triggers.append(Trigger(seq.name, t, g, kind))
    events = []
    for (g, on, end), hit in zip(windows, first, strict=True):
        events.append(
            GestureEvent(
                seq.name,
                g,
                on,
                end,
                None if hit is None else hit[0],
                None if hit is None else hit[1],
            )
        )
    return events, triggers
