"""Synthetic demonstrations: deterministic, realistic, and exactly the recorded format."""

from __future__ import annotations

import filecmp
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from hrc.demos.features import intent_features
from hrc.demos.format import COL_MOCAP_AGE, PRESSURES, read_demo
from hrc.demos.onset import motion_span, suggest_span
from hrc.demos.synth import (
    SynthDemo,
    SynthOptions,
    plan_demo,
    synth_demo,
    synth_demos,
    truth_labels,
)
from hrc.errors import ConfigError
from hrc.robot.intent.features import FeatureBuilder
from hrc.robot.servo.limits import JointLimits

SHORT = SynthOptions(stand_s=(1.0, 1.5))


@cache
def demo(gesture: str, index: int) -> SynthDemo:
    return synth_demo(gesture, index, 42, SHORT)


def test_deterministic_by_seed(tmp_path: Path) -> None:
    a = synth_demos(tmp_path / "a", ["wave"], 1, 3, options=SHORT)
    b = synth_demos(tmp_path / "b", ["grab", "wave"], 1, 3, options=SHORT)
    c = synth_demos(tmp_path / "c", ["wave"], 1, 4, options=SHORT)
    for name in ("human.csv", "robot.csv", "meta.json"):
        assert filecmp.cmp(a[0] / name, b[1] / name, shallow=False)  # independent of the others
        assert not filecmp.cmp(a[0] / name, c[0] / name, shallow=False)
    assert not (a[0] / "labels.csv").exists()  # a recording has no labels


@pytest.mark.parametrize("gesture", ["wave", "grab"])
def test_human_side_is_realistic(gesture: str) -> None:
    d = demo(gesture, 0).demo
    dt = np.diff(d.human_t_s)
    # The glove paces the FRAMEs at ~87 Hz with jitter; lost frames leave gaps.
    assert 0.0110 < float(np.median(dt)) < 0.0120
    assert float(np.std(dt)) > 1e-4
    assert 80.0 < d.meta.human_rate_hz < 90.0
    p = d.human[:, PRESSURES]
    assert np.all(p == np.round(p))
    assert p.min() >= 0
    assert p.max() <= 255
    if gesture == "grab":
        assert p.max() > 150  # the grasp presses
    else:
        assert p.max() < 60
    # Mocap at 100 Hz: the carried sample is at most a frame (plus wake-up) old.
    age = d.human[:, COL_MOCAP_AGE]
    assert np.nanmax(age) < 25.0
    assert np.nanmin(age) > -15.0  # mocap read after the glove frame's read, before building
    # Occlusions happen and are filled (extrapolated) or reported lost.
    assert set(np.unique(d.marker_states)) >= {0, 1}
    # Sequence numbers only go forward, with a few gaps at most.
    seq = d.human[:, 1]
    assert np.all(np.diff(seq) >= 1)


@pytest.mark.parametrize("gesture", ["wave", "grab"])
def test_robot_side_within_limits_and_reacts_after_the_gesture(gesture: str) -> None:
    s = demo(gesture, 1)
    d = s.demo
    lim = JointLimits()
    dt = np.diff(d.robot_t_s)
    assert abs(float(np.median(dt)) - 0.004) < 1e-5
    q = d.robot_q
    assert np.all(q[:, :6] >= lim.lower_array())
    assert np.all(q[:, :6] <= lim.upper_array())
    speed = np.abs(np.diff(q[:, :6], axis=0)) / dt[:, None]
    assert float(speed.max()) < lim.max_speed
    assert np.all((q[:, 6] >= 0) & (q[:, 6] <= 850))
    # Starts and ends at rest; moves in between.
    span = motion_span(d.robot_t_s, q)
    assert span is not None
    assert span.start > 0
    assert span.end < len(q) - 1
    # The arm starts a human-like reaction after the gesture's onset.
    truth = s.truth
    first = truth.index(gesture)
    delay = span.t_start_s - d.human_t_s[first]
    assert 0.3 < delay < 0.9
    if gesture == "grab":
        assert q[:, 6].min() < 320  # gripper closed on the object
    else:
        assert np.ptp(q[:, 0]) > 0.3  # the base swings


def test_per_demo_variation() -> None:
    a, b = demo("grab", 0).demo, demo("grab", 1).demo
    assert len(a.human_t_s) != len(b.human_t_s)
    assert not np.allclose(a.robot_q[-1, :6], b.robot_q[-1, :6], atol=1e-3) or not np.allclose(
        a.robot_q[:, 6].min(), b.robot_q[:, 6].min()
    )


def test_features_equal_the_runtime_builder_on_the_received_frames(tmp_path: Path) -> None:
    s = demo("wave", 0)
    builder = FeatureBuilder()
    ref = np.array([builder.from_frame(a.frame).copy() for a in s.accepted])
    path = synth_demos(tmp_path, ["wave"], 1, 42, options=SHORT)[0]
    got = intent_features(read_demo(path))
    assert got.dtype == np.float32
    assert got.shape == (len(s.accepted), 21)
    assert np.array_equal(got, ref)
    assert got[0, 20] == 0.0  # the first dt


def test_truth_labels_and_label_truth(tmp_path: Path) -> None:
    path = synth_demos(tmp_path, ["grab"], 1, 42, options=SHORT, label_truth=True)[0]
    d = read_demo(path)
    assert d.labels == demo("grab", 0).truth
    assert truth_labels(d, "grab", 0, 42, SHORT) == d.labels
    # One contiguous span of the gesture, stand around it.
    assert d.labels is not None
    idx = [i for i, lab in enumerate(d.labels) if lab == "grab"]
    assert idx == list(range(idx[0], idx[-1] + 1))
    assert d.labels[0] == d.labels[-1] == "stand"


@pytest.mark.parametrize(("gesture", "index"), [("wave", 0), ("wave", 1), ("grab", 0), ("grab", 1)])
def test_suggest_finds_the_true_span(gesture: str, index: int) -> None:
    s = demo(gesture, index)
    sug = suggest_span(s.demo)
    idx = [i for i, lab in enumerate(s.truth) if lab == gesture]
    t = s.demo.human_t_s
    assert sug.method == "hand"
    assert abs(t[sug.start] - t[idx[0]]) < 0.25
    assert abs(t[sug.end] - t[idx[-1]]) < 0.25


def test_bad_requests() -> None:
    with pytest.raises(ConfigError, match="gesture"):
        plan_demo("dance", 0, 1)
    with pytest.raises(ConfigError, match="stand_s"):
        SynthOptions(stand_s=(0.1, 0.2))
    with pytest.raises(ConfigError, match="per_gesture"):
        synth_demos(Path("/nonexistent"), ["wave"], 0, 1)
