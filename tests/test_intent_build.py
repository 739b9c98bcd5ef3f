import numpy as np
import pytest

from hrc.robot.intent.build import (
    build_step_model,
    input_names,
    output_names,
    permute_gates,
    random_weights,
    save_model,
    weights_from_model,
)
from hrc.robot.intent.model_spec import ModelSpec


def test_thesis_parameter_count():
    assert random_weights().n_params() == 183_155


def test_graph_io_and_metadata(tmp_path):
    w = random_weights((8, 4), seed=3)
    spec = ModelSpec(layers=(8, 4))
    model = build_step_model(w, spec)
    assert [i.name for i in model.graph.input] == input_names(2)
    assert [o.name for o in model.graph.output] == output_names(2)
    assert [n.op_type for n in model.graph.node].count("LSTM") == 2
    props = {p.key: p.value for p in model.metadata_props}
    assert ModelSpec.from_metadata(props) == spec
    back = weights_from_model(model)
    for a, b in zip(back.layers, w.layers, strict=True):
        assert np.array_equal(a.w, b.w) and np.array_equal(a.r, b.r)
        assert np.allclose(a.b, b.b)
    assert save_model(tmp_path / "m.onnx", w, spec).stat().st_size > 0


def test_spec_must_match_weights():
    with pytest.raises(ValueError, match="layers"):
        build_step_model(random_weights((8,)), ModelSpec(layers=(4,)))


def test_permute_gates_roundtrip():
    a = np.arange(8.0)
    t = permute_gates(a, "iofc", "ifco")
    assert t.tolist() == [0, 1, 4, 5, 6, 7, 2, 3]
    assert np.array_equal(permute_gates(t, "ifco", "iofc"), a)
