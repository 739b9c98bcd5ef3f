"""Build the stateful one-step ONNX intent model from numpy weights.

Graph: ``x[1,1,F]`` and per layer ``h{i}_in``/``c{i}_in`` ``[1,1,H]`` go through
stacked ONNX ``LSTM`` ops (gates i, o, f, c, as ONNX defines them); the last
hidden state goes through Gemm (Dense) and Softmax to ``probs[1,C]``; each
layer's new state is an output ``h{i}_out``/``c{i}_out`` to feed back next step.
The graph does not normalise: FeatureBuilder applies the mean/std recorded in
the metadata (``hrc.intent.normalisation = "outside"``).

Needs the ``onnx`` package (train/dev extras); the daemon only needs onnxruntime.
"""

from __future__ import annotations

from pathlib import Path
from typing import Final

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from hrc.robot.intent.features import N_FEATURES
from hrc.robot.intent.model_spec import THESIS_LAYERS, ModelSpec
from hrc.robot.intent.numpy_lstm import LayerWeights, StackWeights

#: Opset 17 and IR 8 load in every onnxruntime >= 1.14 (our floor is 1.17).
OPSET: Final[int] = 17
IR_VERSION: Final[int] = 8
ONNX_GATES: Final[str] = "iofc"


def input_names(n_layers: int) -> list[str]:
    return ["x", *(f"{s}{i}_in" for i in range(n_layers) for s in ("h", "c"))]


def output_names(n_layers: int) -> list[str]:
    return ["probs", *(f"{s}{i}_out" for i in range(n_layers) for s in ("h", "c"))]


def permute_gates(a: np.ndarray, src: str, dst: str) -> np.ndarray:
    """Reorder the 4 gate blocks along axis 0, e.g. ONNX "iofc" to PyTorch "ifco"."""
    if sorted(src) != sorted(dst) or sorted(src) != sorted(ONNX_GATES):
        raise ValueError(f"gate orders must be permutations of {ONNX_GATES!r}")
    blocks = np.split(a, 4, axis=0)
    return np.concatenate([blocks[src.index(g)] for g in dst], axis=0)


def random_weights(
    layers: tuple[int, ...] = THESIS_LAYERS,
    seed: int = 0,
    *,
    n_inputs: int = N_FEATURES,
    n_classes: int = 3,
) -> StackWeights:
    """Weights drawn like PyTorch's default init, U(-1/sqrt(H), 1/sqrt(H))."""
    rng = np.random.default_rng(seed)

    def u(shape: tuple[int, ...], h: int) -> np.ndarray:
        k = 1.0 / np.sqrt(h)
        return rng.uniform(-k, k, size=shape).astype(np.float32)

    out: list[LayerWeights] = []
    n_in = n_inputs
    for h in layers:
        out.append(LayerWeights(w=u((4 * h, n_in), h), r=u((4 * h, h), h), b=u((4 * h,), h)))
        n_in = h
    return StackWeights(
        layers=tuple(out), dense_w=u((n_classes, n_in), n_in), dense_b=u((n_classes,), n_in)
    )


def build_step_model(weights: StackWeights, spec: ModelSpec) -> onnx.ModelProto:
    """The one-step model with ``spec`` in its metadata; checked by ``onnx.checker``."""
    if weights.sizes != spec.layers:
        raise ValueError(f"weights have layers {weights.sizes}, spec says {spec.layers}")
    if weights.n_classes != len(spec.classes) or weights.n_inputs != spec.n_features:
        raise ValueError("weights and spec disagree on the number of classes or inputs")
    n = len(weights.layers)
    f32 = TensorProto.FLOAT
    inputs = [helper.make_tensor_value_info("x", f32, [1, 1, weights.n_inputs])]
    outputs = [helper.make_tensor_value_info("probs", f32, [1, weights.n_classes])]
    inits: list[TensorProto] = []
    nodes: list[onnx.NodeProto] = []
    x = "x"
    for i, lw in enumerate(weights.layers):
        h = lw.hidden
        for s in ("h", "c"):
            inputs.append(helper.make_tensor_value_info(f"{s}{i}_in", f32, [1, 1, h]))
            outputs.append(helper.make_tensor_value_info(f"{s}{i}_out", f32, [1, 1, h]))
        # ONNX has two biases (Wb, Rb); the combined bias goes in Wb and Rb is zero.
        bias = np.concatenate([lw.b, np.zeros_like(lw.b)])[None, :]
        inits += [
            numpy_helper.from_array(lw.w[None, :, :], f"W{i}"),
            numpy_helper.from_array(lw.r[None, :, :], f"R{i}"),
            numpy_helper.from_array(bias, f"B{i}"),
        ]
        nodes.append(
            helper.make_node(
                "LSTM",
                [x, f"W{i}", f"R{i}", f"B{i}", "", f"h{i}_in", f"c{i}_in"],
                ["", f"h{i}_out", f"c{i}_out"],
                name=f"lstm{i}",
                hidden_size=h,
            )
        )
        # With one timestep Y_h [1 dir, 1 batch, H] is exactly the next layer's X [1, 1, H].
        x = f"h{i}_out"
    inits += [
        numpy_helper.from_array(weights.dense_w, "dense_w"),
        numpy_helper.from_array(weights.dense_b, "dense_b"),
    ]
    nodes += [
        helper.make_node("Flatten", [x], ["last_h"], axis=2, name="flatten"),
        helper.make_node(
            "Gemm", ["last_h", "dense_w", "dense_b"], ["logits"], transB=1, name="dense"
        ),
        helper.make_node("Softmax", ["logits"], ["probs"], axis=-1, name="softmax"),
    ]
    graph = helper.make_graph(nodes, "hrc_intent_step", inputs, outputs, initializer=inits)
    model = helper.make_model(
        graph, opset_imports=[helper.make_opsetid("", OPSET)], producer_name="hrc"
    )
    model.ir_version = IR_VERSION
    helper.set_model_props(model, spec.to_metadata())
    onnx.checker.check_model(model, full_check=True)
    assert input_names(n) == [v.name for v in model.graph.input]
    return model


def weights_from_model(model: onnx.ModelProto) -> StackWeights:
    """The numpy-layout weights of a model made by ``build_step_model``."""
    inits = {t.name: numpy_helper.to_array(t) for t in model.graph.initializer}
    layers: list[LayerWeights] = []
    i = 0
    while f"W{i}" in inits:
        b = inits[f"B{i}"][0]
        half = b.shape[0] // 2
        layers.append(
            LayerWeights(
                w=np.ascontiguousarray(inits[f"W{i}"][0], dtype=np.float32),
                r=np.ascontiguousarray(inits[f"R{i}"][0], dtype=np.float32),
                b=(b[:half] + b[half:]).astype(np.float32),
            )
        )
        i += 1
    return StackWeights(
        layers=tuple(layers),
        dense_w=inits["dense_w"].astype(np.float32),
        dense_b=inits["dense_b"].astype(np.float32),
    )


def save_model(path: str | Path, weights: StackWeights, spec: ModelSpec) -> Path:
    """Build and write the model; returns the path."""
    p = Path(path)
    onnx.save_model(build_step_model(weights, spec), p)
    return p
