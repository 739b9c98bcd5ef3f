"""Export: the one-step ONNX model from trained weights, its metadata, and the parity
proof that fails loudly."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from hrc.learn.history import TrainingHistory, history_path  # noqa: E402
from hrc.robot.intent.features import N_FEATURES  # noqa: E402
from hrc.robot.intent.model_spec import THESIS_LAYERS  # noqa: E402
from hrc.robot.intent.onnx_model import IntentModel  # noqa: E402
from hrc.train.export import ExportError, export_intent  # noqa: E402
from hrc.train.intent import TrainConfig, TrainedIntent  # noqa: E402
from hrc.train.net import IntentNet, to_stack_weights  # noqa: E402

CLASSES = ("stand", "wave", "grab")


def _trained(sizes: tuple[int, ...], seed: int = 0) -> TrainedIntent:
    """A TrainedIntent around an untrained net: export does not care how weights came."""
    torch.manual_seed(seed)
    net = IntentNet(N_FEATURES, sizes, (0.0,) * len(sizes), 3).eval()
    with torch.no_grad():
        for lstm in net.layers:
            lstm.bias_hh_l0.uniform_(-0.3, 0.3)
    rng = np.random.default_rng(seed)
    mean = rng.normal(0, 50, N_FEATURES).astype(np.float32)
    std = rng.uniform(1, 80, N_FEATURES).astype(np.float32)
    weights = to_stack_weights(net)
    hist = TrainingHistory(
        (), 0, False, CLASSES, sizes, weights.n_params(), net.n_params(), ("a",), ("b",)
    )
    return TrainedIntent(
        weights, CLASSES, mean, std, hist, TrainConfig(sizes=sizes, threshold=0.85), net
    )


def _raw(t: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return (rng.normal(0, 60, (t, N_FEATURES))).astype(np.float32)


def test_export_metadata_history_and_parity(tmp_path):
    tr = _trained((16, 8))
    path = tmp_path / "m.onnx"
    rep = export_intent(tr, path, held_out=[_raw(120, 1), _raw(40, 2)])
    assert rep.max_abs_diff <= 1e-5 and rep.n_steps == 160 and rep.n_sequences == 2
    m = IntentModel.load(path)
    assert m.spec.classes == CLASSES
    assert m.spec.layers == (16, 8)
    assert m.spec.threshold == 0.85
    np.testing.assert_array_equal(m.spec.mean_array(), tr.mean)
    np.testing.assert_array_equal(m.spec.std_array(), tr.std)
    assert rep.history_path == history_path(path)
    assert TrainingHistory.load(path) == tr.history
    # A state input of the right per-layer size: the one-step stateful graph.
    assert [i.name for i in m.session.get_inputs()] == ["x", "h0_in", "c0_in", "h1_in", "c1_in"]


def test_thesis_architecture_parity_over_a_long_sequence(tmp_path):
    rep = export_intent(_trained(THESIS_LAYERS, 1), tmp_path / "t.onnx", held_out=[_raw(400, 3)])
    assert rep.max_abs_diff <= 1e-5


def test_a_model_that_differs_is_refused_and_not_kept(tmp_path):
    tr = _trained((16, 8))
    with torch.no_grad():  # the torch net no longer matches the weights being exported
        tr.net.layers[1].weight_hh_l0[0, 0] += 0.5
    path = tmp_path / "bad.onnx"
    with pytest.raises(ExportError, match="differ"):
        export_intent(tr, path, held_out=[_raw(80, 4)])
    assert not path.exists()
    assert not history_path(path).exists()


def test_gate_order_mistake_is_caught(tmp_path):
    # Export torch's own i,f,g,o layout as if it were ONNX's i,o,f,c: parity must fail.
    tr = _trained((8,))
    lw = tr.weights.layers[0]
    from hrc.robot.intent.build import permute_gates  # noqa: PLC0415
    from hrc.robot.intent.numpy_lstm import LayerWeights, StackWeights  # noqa: PLC0415

    wrong = LayerWeights(*(permute_gates(a, "iofc", "ifco") for a in (lw.w, lw.r, lw.b)))
    tr.weights = StackWeights((wrong,), tr.weights.dense_w, tr.weights.dense_b)
    with pytest.raises(ExportError):
        export_intent(tr, tmp_path / "g.onnx", held_out=[_raw(50, 5)])


def test_nothing_held_out_is_an_error(tmp_path):
    with pytest.raises(ExportError, match="held-out"):
        export_intent(_trained((8,)), tmp_path / "x.onnx", held_out=[])
