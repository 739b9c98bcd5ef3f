"""Labelled sequences, class order, gap splitting, normalisation and the history file."""

from __future__ import annotations

import contextlib
import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hrc.errors import ConfigError
from hrc.learn.history import EpochRecord, TrainingHistory, history_path
from hrc.learn.metrics import gesture_runs
from hrc.learn.sequences import (
    LabelledSequence,
    classes_from_labels,
    encode_labels,
    normalisation,
    normalise,
    split_at_gaps,
)
from hrc.robot.intent.features import DT_INDEX, N_FEATURES, FeatureBuilder


def _seq(t: list[float], labels: list[str] | None = None, name: str = "s") -> LabelledSequence:
    n = len(t)
    rng = np.random.default_rng(n)
    feats = rng.normal(size=(n, N_FEATURES)).astype(np.float32)
    return LabelledSequence(name, feats, tuple(labels or ["stand"] * n), np.asarray(t, float))


def test_class_order_is_rest_then_thesis_then_sorted_whatever_the_demo_order():
    a = classes_from_labels([["grab", "stand"], ["zap", "wave", "alpha"]])
    b = classes_from_labels([["alpha", "wave"], ["stand", "zap", "grab"]])
    assert a == b == ("stand", "wave", "grab", "alpha", "zap")


def test_classes_need_rest_and_a_gesture():
    with pytest.raises(ConfigError, match="stand"):
        classes_from_labels([["wave", "grab"]])
    with pytest.raises(ConfigError, match="gesture"):
        classes_from_labels([["stand"]])


def test_encode_labels_and_unknown_label():
    assert encode_labels(["stand", "grab", "wave"], ("stand", "wave", "grab")).tolist() == [0, 2, 1]
    with pytest.raises(ConfigError, match="'jump'"):
        encode_labels(["stand", "jump"], ("stand", "wave"), source="d1")


def test_sequence_rejects_bad_shapes_and_non_finite():
    with pytest.raises(ConfigError, match="agree"):
        LabelledSequence("x", np.zeros((3, N_FEATURES), np.float32), ("stand",) * 2, np.zeros(3))
    with pytest.raises(ConfigError, match=r"\(T, 21\)"):
        LabelledSequence("x", np.zeros((3, 20), np.float32), ("stand",) * 3, np.zeros(3))
    bad = np.zeros((2, N_FEATURES), np.float32)
    bad[1, 3] = np.nan
    with pytest.raises(ConfigError, match="finite"):
        LabelledSequence("x", bad, ("stand",) * 2, np.zeros(2))
    with pytest.raises(ConfigError, match="empty"):
        LabelledSequence("x", np.zeros((0, N_FEATURES), np.float32), (), np.zeros(0))


def test_split_at_gaps_cuts_where_the_daemon_resets_and_zeroes_dt():
    t = [0.0, 0.01, 0.02, 0.5, 0.51, 0.4, 0.41]  # a 480 ms gap, then time going back
    parts = split_at_gaps(_seq(t), 0.1)
    assert [len(p) for p in parts] == [3, 2, 2]
    assert [p.name for p in parts] == ["s#0", "s#1", "s#2"]
    assert all(p.features[0, DT_INDEX] == 0.0 for p in parts)
    assert parts[1].t_s.tolist() == [0.5, 0.51]
    whole = split_at_gaps(_seq([0.0, 0.01, 0.02]), 0.1)
    assert len(whole) == 1 and whole[0].name == "s"


@given(st.lists(st.floats(0.0, 0.3), min_size=1, max_size=60), st.floats(0.01, 0.2))
def test_split_at_gaps_keeps_every_row_once(dts: list[float], gap: float):
    t = np.cumsum(dts).tolist()
    seq = _seq(t)
    parts = split_at_gaps(seq, gap)
    assert sum(len(p) for p in parts) == len(seq)
    assert np.concatenate([p.t_s for p in parts]).tolist() == seq.t_s.tolist()
    for p in parts:
        assert np.all(np.diff(p.t_s) <= gap)


def test_normalisation_matches_feature_builder_arithmetic():
    rng = np.random.default_rng(1)
    a = (rng.normal(size=(50, N_FEATURES)) * 100 + 7).astype(np.float32)
    b = (rng.normal(size=(30, N_FEATURES)) * 100 - 3).astype(np.float32)
    a[:, 4] = 5.0
    b[:, 4] = 5.0  # constant over the training set: std 1, not 1 / 0
    mean, std = normalisation([a, b])
    rows = np.concatenate([a, b]).astype(np.float64)
    np.testing.assert_allclose(mean, rows.mean(0), rtol=1e-6)
    assert std[4] == 1.0
    fb = FeatureBuilder(mean, std)
    x = normalise(a, mean, std)
    for k in range(3):
        row = a[k]
        got = fb.build(row[:15], row[15:20], 0).copy()
        # FeatureBuilder computes dt itself (0 here); the 20 others must be bit-identical.
        assert np.array_equal(got[:DT_INDEX], x[k, :DT_INDEX])
    with pytest.raises(ConfigError):
        normalisation([])


@given(st.lists(st.sampled_from(["stand", "wave", "grab"]), min_size=1, max_size=80))
def test_gesture_runs_cover_every_non_rest_frame(labels: list[str]):
    runs = gesture_runs(labels, "stand")
    covered = [False] * len(labels)
    for g, a, b in runs:
        assert all(labels[i] == g for i in range(a, b))
        assert a == 0 or labels[a - 1] != g
        assert b == len(labels) or labels[b] != g
        for i in range(a, b):
            covered[i] = True
    assert covered == [x != "stand" for x in labels]


def _history(n: int = 3) -> TrainingHistory:
    epochs = tuple(
        EpochRecord(i + 1, 1.0 / (i + 1), 1.1 / (i + 1), 0.5, 0.6, 0.1) for i in range(n)
    )
    return TrainingHistory(
        epochs, n, False, ("stand", "wave"), (8,), 1000, 1032, ("a",), ("b",), {"lr": 0.01}
    )


def test_history_round_trip_and_path(tmp_path):
    h = _history()
    model = tmp_path / "m.onnx"
    assert h.save(model) == tmp_path / "m.onnx.history.json" == history_path(model)
    assert TrainingHistory.load(model) == h
    assert TrainingHistory.load(tmp_path / "other.onnx") is None


def test_history_rejects_malformed(tmp_path):
    good = json.loads(_history().to_json())
    for bad in (
        "not json",
        json.dumps([1, 2]),
        json.dumps({**good, "format": "other"}),
        json.dumps({k: v for k, v in good.items() if k != "epochs"}),
        json.dumps({**good, "epochs": [{"epoch": 1}]}),
        json.dumps({**good, "layers": ["x"]}),
        json.dumps({**good, "epochs": [{**good["epochs"][0], "train_loss": -1.0}]}),
    ):
        with pytest.raises(ConfigError):
            TrainingHistory.from_json(bad, source="h.json")


@settings(max_examples=200)
@given(st.text(max_size=200) | st.binary(max_size=200).map(lambda b: b.decode("latin-1")))
def test_history_parser_never_crashes_on_garbage(text: str):
    with contextlib.suppress(ConfigError):
        TrainingHistory.from_json(text)


@given(st.integers(1, 30))
def test_history_text_cut_anywhere_is_refused_not_crashed(n: int):
    text = _history(n).to_json()
    for cut in range(0, len(text) - 1, max(1, len(text) // 25)):
        with pytest.raises(ConfigError):
            TrainingHistory.from_json(text[:cut])
