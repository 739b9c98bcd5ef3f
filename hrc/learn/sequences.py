"""Labelled feature sequences: the unit of training and evaluation.

A sequence is one stretch of a demonstration that the robot daemon would see
with its LSTM state carried: raw (unnormalised) features ``(T, 21)`` float32 in
the order of ``hrc.robot.intent.features``, one class name per row, and the
glove time of each row in seconds. The daemon resets the model on a new session
and after a gap longer than its staleness bound, so ``split_at_gaps`` cuts a
demonstration there too, and the first row of every piece gets dt = 0, as the
daemon's ``FeatureBuilder`` gives it after a reset.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from hrc.errors import ConfigError
from hrc.robot.intent.features import DT_INDEX, N_FEATURES
from hrc.robot.intent.model_spec import THESIS_CLASSES

FloatArray = npt.NDArray[np.float32]
IntArray = npt.NDArray[np.int64]
REST_CLASS = "stand"
#: The smallest std kept; a feature constant over the training set gets std 1
#: (it then only shifts by its mean, instead of blowing up by 1 / ~0).
MIN_STD = 1e-6


@dataclass(frozen=True, slots=True, eq=False)
class LabelledSequence:
    """Raw features ``(T, 21)``, one label per row, glove times ``(T,)`` in seconds."""

    name: str
    features: FloatArray
    labels: tuple[str, ...]
    t_s: npt.NDArray[np.float64]
    #: Per row: may this frame's hand data start a response (``hrc.robot.intent.trust``);
    #: None = every row.
    trusted: npt.NDArray[np.bool_] | None = None

    def __post_init__(self) -> None:
        t = len(self.labels)
        if self.features.ndim != 2 or self.features.shape[1] != N_FEATURES:
            raise ConfigError(
                f"features must be (T, {N_FEATURES}), got {self.features.shape}", source=self.name
            )
        if self.features.shape[0] != t or self.t_s.shape != (t,):
            raise ConfigError(
                f"{self.features.shape[0]} feature rows, {t} labels and "
                f"{self.t_s.shape[0]} times must agree",
                source=self.name,
            )
        if t == 0:
            raise ConfigError("empty sequence", source=self.name)
        if not np.all(np.isfinite(self.features)) or not np.all(np.isfinite(self.t_s)):
            raise ConfigError("features and times must be finite", source=self.name)

    def __len__(self) -> int:
        return len(self.labels)

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0])


def classes_from_labels(label_sets: Iterable[Sequence[str]]) -> tuple[str, ...]:
    """The class names seen, rest class first, then the thesis order, then sorted.

    The order is a function of the set of names only, never of the demo order,
    so two runs over the same demonstrations give the same output layout.
    """
    seen: set[str] = set()
    for labels in label_sets:
        seen.update(labels)
    if REST_CLASS not in seen:
        raise ConfigError(f"no {REST_CLASS!r} frames in the labels: the model needs a rest class")
    if len(seen) < 2:
        raise ConfigError(f"need at least one gesture besides {REST_CLASS!r}")
    known = [c for c in THESIS_CLASSES if c in seen]
    return (REST_CLASS, *(c for c in known if c != REST_CLASS), *sorted(seen - set(known)))


def encode_labels(labels: Sequence[str], classes: Sequence[str], *, source: str = "") -> IntArray:
    """Class indices of ``labels``; ``ConfigError`` names an unknown label."""
    index = {c: i for i, c in enumerate(classes)}
    try:
        return np.fromiter((index[x] for x in labels), dtype=np.int64, count=len(labels))
    except KeyError as e:
        bad = e.args[0]
        raise ConfigError(f"label {bad!r} is not one of {list(classes)}", source=source) from None


def split_at_gaps(seq: LabelledSequence, max_gap_s: float) -> list[LabelledSequence]:
    """Cut where the glove time jumps by more than ``max_gap_s`` or goes back.

    Each piece starts with dt = 0: the daemon resets features, model and policy there.
    """
    dt = np.diff(seq.t_s)
    cuts = (np.flatnonzero((dt > max_gap_s) | (dt < 0)) + 1).tolist()
    bounds = [0, *cuts, len(seq)]
    out: list[LabelledSequence] = []
    for k, (a, b) in enumerate(itertools.pairwise(bounds)):
        feats = seq.features[a:b].copy()
        feats[0, DT_INDEX] = 0.0
        name = seq.name if len(bounds) == 2 else f"{seq.name}#{k}"
        trusted = None if seq.trusted is None else seq.trusted[a:b].copy()
        out.append(
            LabelledSequence(name, feats, seq.labels[a:b], seq.t_s[a:b].copy(), trusted)
        )
    return out


def normalisation(features: Sequence[FloatArray]) -> tuple[FloatArray, FloatArray]:
    """Per-feature mean and std over every row of ``features`` (the training set).

    Computed in float64 (hundreds of thousands of rows); a (near) constant
    feature gets std 1.
    """
    if not features:
        raise ConfigError("no training rows to compute the normalisation from")
    rows = np.concatenate([np.asarray(f, dtype=np.float64) for f in features], axis=0)
    mean = rows.mean(axis=0)
    std = rows.std(axis=0)
    std[std < MIN_STD] = 1.0
    return mean.astype(np.float32), std.astype(np.float32)


def normalise(features: FloatArray, mean: FloatArray, std: FloatArray) -> FloatArray:
    """``(x - mean) * (1 / std)`` in float32, the same arithmetic as ``FeatureBuilder``."""
    inv = (1.0 / std.astype(np.float32)).astype(np.float32)
    out: FloatArray = (features.astype(np.float32) - mean.astype(np.float32)) * inv
    return out
