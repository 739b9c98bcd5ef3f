"""Labelled sequences from demonstration folders (``hrc.demos``).

Features come from ``hrc.demos.features.intent_features`` (the runtime's
``FeatureBuilder`` on each recorded FRAME); times are the glove clock, as the
daemon's decision policy sees them; labels are the folder's ``labels.csv``.
Each demonstration is then cut at gaps (``split_at_gaps``), where the daemon
would reset its state.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np

from hrc.demos.features import intent_features
from hrc.demos.format import COL_FLAGS, Demonstration, read_demos
from hrc.errors import ConfigError
from hrc.learn.sequences import LabelledSequence, split_at_gaps
from hrc.robot.intent.trust import frame_trusted


def demo_name(demo: Demonstration, index: int) -> str:
    return demo.path.name if demo.path is not None else f"{demo.meta.gesture}-{index}"


def demo_sequence(demo: Demonstration, name: str) -> LabelledSequence:
    """One demonstration, whole; ``ConfigError`` when it has no labels."""
    if demo.labels is None:
        raise ConfigError(
            "demonstration has no labels.csv: label it before training or evaluating",
            source=str(demo.path or name),
        )
    t_s = demo.t_glove_ns.astype(np.float64) * 1e-9
    flags = demo.human[:, COL_FLAGS].astype(np.int64)
    states = demo.marker_states
    trusted = np.array(
        [frame_trusted(int(f), s) for f, s in zip(flags, states, strict=True)], dtype=bool
    )
    return LabelledSequence(name, intent_features(demo), tuple(demo.labels), t_s, trusted)


def load_sequences(
    paths: Iterable[str | Path], max_gap_s: float
) -> tuple[list[LabelledSequence], list[str]]:
    """Pieces of every demonstration under ``paths`` and, per piece, its demo's name."""
    seqs: list[LabelledSequence] = []
    groups: list[str] = []
    for i, demo in enumerate(read_demos(paths)):
        name = demo_name(demo, i)
        for piece in split_at_gaps(demo_sequence(demo, name), max_gap_s):
            seqs.append(piece)
            groups.append(name)
    if not seqs:
        raise ConfigError("no demonstrations found")
    return seqs, groups
