import tracemalloc

import numpy as np
import onnx
import pytest

from hrc.errors import ConfigError
from hrc.robot.intent.build import build_step_model, random_weights, save_model
from hrc.robot.intent.model_spec import KEY_FEATURE_VERSION, ModelSpec
from hrc.robot.intent.numpy_lstm import NumpyLstm
from hrc.robot.intent.onnx_model import IntentModel

SMALL = (16, 8)


@pytest.fixture(scope="module")
def thesis():
    w = random_weights(seed=5)
    data = build_step_model(w, ModelSpec()).SerializeToString()
    return w, data


def test_matches_numpy_over_200_steps(thesis):
    w, data = thesis
    model, ref = IntentModel.from_bytes(data), NumpyLstm(w)
    rng = np.random.default_rng(0)
    for _ in range(200):
        x = (rng.normal(size=21) * 3).astype(np.float32)
        np.testing.assert_allclose(model.step(x), ref.step(x), atol=1e-5)
    for (h1, c1), (h2, c2) in zip(model.state(), ref.state(), strict=True):
        np.testing.assert_allclose(h1, h2, atol=1e-5)
        np.testing.assert_allclose(c1, c2, atol=1e-5)


def test_reset_restores_initial_output(thesis):
    _, data = thesis
    model = IntentModel.from_bytes(data)
    x = np.ones(21, dtype=np.float32)
    first = model.step(x).copy()
    second = model.step(x).copy()
    assert not np.allclose(first, second, atol=1e-7)
    model.reset()
    assert all(not h.any() and not c.any() for h, c in model.state())
    np.testing.assert_array_equal(model.step(x), first)


def test_step_returns_same_view(thesis):
    _, data = thesis
    model = IntentModel.from_bytes(data)
    a = model.step(np.zeros(21, dtype=np.float32))
    b = model.step(np.ones(21, dtype=np.float32))
    assert a is b and a.shape == (3,) and a.sum() == pytest.approx(1.0, abs=1e-6)


def test_no_allocation_per_step(thesis):
    _, data = thesis
    model = IntentModel.from_bytes(data)
    x = np.ones(21, dtype=np.float32)
    for _ in range(50):
        model.step(x)
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        for _ in range(1000):
            model.step(x)
        after = tracemalloc.get_traced_memory()[0]
    finally:
        tracemalloc.stop()
    assert after - before < 2048


def test_load_file(tmp_path):
    path = save_model(tmp_path / "m.onnx", random_weights(SMALL), ModelSpec(layers=SMALL))
    model = IntentModel.load(path)
    assert model.spec.layers == SMALL and model.spec.source == str(path)


def test_wrong_metadata_is_config_error(tmp_path):
    model = build_step_model(random_weights(SMALL), ModelSpec(layers=SMALL))
    for p in model.metadata_props:
        if p.key == KEY_FEATURE_VERSION:
            p.value = "9"
    path = tmp_path / "bad.onnx"
    onnx.save_model(model, path)
    with pytest.raises(ConfigError, match=r"bad\.onnx.*feature spec 9, this code builds spec 1"):
        IntentModel.load(path)


def test_metadata_graph_mismatch_is_config_error():
    model = build_step_model(random_weights(SMALL), ModelSpec(layers=SMALL))
    del model.metadata_props[:]
    onnx.helper.set_model_props(model, ModelSpec(layers=(16, 4)).to_metadata())
    with pytest.raises(ConfigError, match="graph inputs"):
        IntentModel.from_bytes(model.SerializeToString())


def test_not_a_model_is_config_error(tmp_path):
    path = tmp_path / "junk.onnx"
    path.write_bytes(b"not onnx")
    with pytest.raises(ConfigError, match="cannot load"):
        IntentModel.load(path)
