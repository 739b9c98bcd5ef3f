"""Evaluation on the daemon's code path, checked with an oracle model whose output
is known frame by frame, and against the numpy reference for a random model."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from hrc.errors import ConfigError
from hrc.learn.evaluate import evaluate, write_report
from hrc.learn.history import EpochRecord, TrainingHistory
from hrc.learn.sequences import LabelledSequence
from hrc.robot.intent.build import random_weights, save_model
from hrc.robot.intent.decision import DecisionConfig, DecisionPolicy
from hrc.robot.intent.features import N_FEATURES, FeatureBuilder
from hrc.robot.intent.model_spec import ModelSpec
from hrc.robot.intent.numpy_lstm import LayerWeights, NumpyLstm, StackWeights

HZ = 87.0
WAVE_F, GRAB_F = 15, 16  # thumb and index pressure drive the oracle


def oracle_weights() -> StackWeights:
    """One LSTM layer of 2 units: unit 0 follows feature 15 (wave), unit 1 feature 16
    (grab); no memory (forget gate shut), so p(class) switches within one frame."""
    w = np.zeros((8, N_FEATURES), np.float32)
    b = np.zeros(8, np.float32)
    b[0:2], b[2:4], b[4:6], b[6:8] = 20.0, 20.0, -20.0, -5.0  # gates i, o, f, c (ONNX order)
    w[6, WAVE_F] = w[7, GRAB_F] = 1.0  # c~ = tanh(x - 5): -1 at 0, +1 at 10
    layer = LayerWeights(w=w, r=np.zeros((8, 2), np.float32), b=b)
    dense_w = np.array([[0.0, 0.0], [20.0, 0.0], [0.0, 20.0]], np.float32)
    return StackWeights((layer,), dense_w, np.zeros(3, np.float32))


@pytest.fixture(scope="module")
def oracle(tmp_path_factory: pytest.TempPathFactory):
    p = tmp_path_factory.mktemp("m") / "oracle.onnx"
    save_model(p, oracle_weights(), ModelSpec(layers=(2,)))
    return p


def sequence(
    name: str,
    spans: list[tuple[str, float, float]],
    high: list[tuple[int, float, float]],
    duration: float,
    gap_at: float | None = None,
) -> LabelledSequence:
    """Labels from ``spans`` (gesture, start, end); feature k = 10 inside ``high`` spans."""
    t = np.arange(0.0, duration, 1.0 / HZ)
    if gap_at is not None:
        t = np.where(t >= gap_at, t + 0.3, t)
    lab = ["stand"] * len(t)
    feats = np.zeros((len(t), N_FEATURES), np.float32)
    for i, x in enumerate(t):
        for g, a, b in spans:
            if a <= x < b:
                lab[i] = g
        for k, a, b in high:
            if a <= x < b:
                feats[i, k] = 10.0
    return LabelledSequence(name, feats, tuple(lab), t)


def test_latency_false_wrong_repeat_and_accuracy(oracle):
    seqs = [
        # A wave the model sees 150 ms late, for 0.5 s: detected once.
        sequence("w", [("wave", 1.0, 2.0)], [(WAVE_F, 1.15, 1.65)], 3.0),
        # A grab seen at once for 2.6 s: detected, then repeats after the 1 s refractory.
        sequence("g", [("grab", 1.0, 3.6)], [(GRAB_F, 1.0, 3.6)], 4.5),
        # Stand with a 200 ms grab burst: a false trigger.
        sequence("s", [], [(GRAB_F, 1.0, 1.2)], 3.0),
        # A wave the model calls grab: a wrong detection, not detected.
        sequence("x", [("wave", 1.0, 2.0)], [(GRAB_F, 1.0, 2.0)], 3.0),
        # A wave never seen: missed.
        sequence("m", [("wave", 1.0, 2.0)], [], 3.0),
    ]
    rep = evaluate(oracle, seqs)
    by = {e.sequence: e for e in rep.gestures}
    hold = rep.decision["min_time_s"]
    assert by["w"].detected
    # Frame grid: up to one period late at the first high frame and one at the hold.
    assert 0.15 + hold <= by["w"].latency_s <= 0.15 + hold + 2 / HZ
    assert by["g"].detected and hold <= by["g"].latency_s <= hold + 2 / HZ
    assert by["x"].detected_as == "grab" and not by["x"].detected
    assert by["m"].detected_s is None and not by["m"].detected
    kinds = [(t.sequence, t.kind) for t in rep.triggers]
    assert kinds.count(("g", "repeat")) == 2  # at ~1.06 + 1 s and + 2 s
    assert [t.sequence for t in rep.false_triggers()] == ["s"]
    assert rep.triggers[-1].kind != "false"
    assert rep.false_triggers_per_min > 0
    # Frames: the oracle is wrong exactly where the features disagree with the labels.
    wrong = sum(
        sum(
            1
            for x, lab, f in zip(s.t_s, s.labels, s.features, strict=True)
            if lab != ("wave" if f[WAVE_F] else "grab" if f[GRAB_F] else "stand")
        )
        for s in seqs
    )
    assert rep.n_frames == sum(len(s) for s in seqs)
    assert rep.frame_accuracy == pytest.approx(1 - wrong / rep.n_frames)
    goals = {g.name: g.passed for g in rep.goals}
    assert goals == {
        "frame accuracy": False,
        "gestures detected": False,
        "false triggers": False,
        "median detection latency (s)": True,
    }


def test_all_goals_pass_for_a_perfect_oracle_and_stand_minutes(oracle):
    seqs = [
        sequence(f"w{k}", [("wave", 1.0, 2.5)], [(WAVE_F, 1.0, 2.5)], 4.0) for k in range(3)
    ] + [sequence("g", [("grab", 1.0, 2.5)], [(GRAB_F, 1.0, 2.5)], 4.0)]
    rep = evaluate(oracle, seqs, DecisionConfig(refractory_s=5.0))
    assert all(g.passed for g in rep.goals), rep.goals
    assert rep.frame_accuracy == 1.0
    assert [t.kind for t in rep.triggers] == ["detection"] * 4
    assert rep.rest_s == pytest.approx(4 * 2.5, abs=4 * 2 / HZ)
    assert rep.false_triggers_per_min == 0.0


def test_a_gap_resets_like_the_daemon(oracle):
    # The wave is high across a 300 ms gap: the hold restarts after it.
    s = sequence("g", [("wave", 1.0, 3.0)], [(WAVE_F, 1.0, 3.0)], 3.0, gap_at=1.03)
    rep = evaluate(oracle, [s])
    assert rep.resets == 1
    assert rep.gestures[0].detected
    # Detected min_time_s after the gap, not 60 ms after the onset.
    assert rep.gestures[0].latency_s >= 0.3 + rep.decision["min_time_s"]


def test_matches_an_independent_numpy_run(tmp_path):
    weights = random_weights((8, 4), seed=3)
    rng = np.random.default_rng(0)
    mean = rng.normal(size=N_FEATURES).tolist()
    std = rng.uniform(0.5, 2, N_FEATURES).tolist()
    path = tmp_path / "r.onnx"
    save_model(
        path, weights, ModelSpec(layers=(8, 4), mean=tuple(mean), std=tuple(std), threshold=0.4)
    )
    seqs = []
    for k in range(3):
        t = np.cumsum(rng.uniform(0.009, 0.014, 120))
        feats = rng.normal(size=(120, N_FEATURES)).astype(np.float32)
        lab = tuple(rng.choice(["stand", "wave", "grab"], 120).tolist())
        seqs.append(LabelledSequence(f"r{k}", feats, lab, t))
    rep = evaluate(path, seqs, DecisionConfig(threshold=0.4, min_time_s=0.0))
    ref = NumpyLstm(weights)
    conf = np.zeros((3, 3), int)
    n_trig = 0
    for s in seqs:
        ref.reset()
        fb = FeatureBuilder(mean, std)
        pol = DecisionPolicy(0.4, min_time_s=0.0)
        for x, lab, t in zip(s.features, s.labels, s.t_s, strict=True):
            p = ref.step(fb.build(x[:15], x[15:20], round(t * 1e9))).copy()
            conf[("stand", "wave", "grab").index(lab), int(np.argmax(p))] += 1
            n_trig += pol.feed(t, p) is not None
    assert np.array_equal(np.asarray(rep.confusion), conf)
    assert len(rep.triggers) == n_trig


def test_bad_inputs_are_config_errors(oracle, tmp_path):
    s = sequence("w", [("wave", 1.0, 2.0)], [], 3.0)
    with pytest.raises(ConfigError, match="classes"):
        evaluate(oracle, [s], DecisionConfig(classes=("stand", "wave")))
    with pytest.raises(ConfigError, match="no sequences"):
        evaluate(oracle, [])
    odd = LabelledSequence("o", s.features, ("jump",) * len(s), s.t_s)
    with pytest.raises(ConfigError, match="jump"):
        evaluate(oracle, [odd])
    with pytest.raises(ConfigError):
        evaluate(tmp_path / "missing.onnx", [s])


def test_report_files_and_history(oracle, tmp_path):
    h = TrainingHistory(
        (EpochRecord(1, 0.5, 0.6, 0.8, 0.7, 0.1), EpochRecord(2, 0.2, 0.3, 0.9, 0.9, 0.1)),
        2,
        False,
        ("stand", "wave", "grab"),
        (2,),
        57,
        73,
        ("a",),
        ("b",),
    )
    h.save(oracle)
    try:
        seqs = [
            sequence("w", [("wave", 1.0, 2.0)], [(WAVE_F, 1.0, 2.0)], 3.0),
            sequence("s", [], [(GRAB_F, 1.0, 1.2)], 3.0),
        ]
        rep = evaluate(oracle, seqs)
        files = write_report(rep, tmp_path / "out")
    finally:
        (oracle.parent / "oracle.onnx.history.json").unlink()
    names = {f.name for f in files}
    assert {"report.md", "report.json"} <= names
    d = json.loads((tmp_path / "out" / "report.json").read_text())
    assert d["frame_accuracy"] == rep.frame_accuracy
    assert d["false_triggers"] == 1
    assert d["history"]["best_epoch"] == 2
    assert d["confusion"] == [list(r) for r in rep.confusion]
    md = (tmp_path / "out" / "report.md").read_text()
    assert "| false triggers | 1 | 0 | FAIL |" in md
    assert "57 parameters in Keras' count (73 in PyTorch's" in md
    assert "false grab" in md
    if "loss.png" in names:  # matplotlib installed
        assert (tmp_path / "out" / "loss.png").read_bytes()[:4] == b"\x89PNG"
    assert not math.isnan(d["median_latency_s"])
