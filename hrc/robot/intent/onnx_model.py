"""The intent model under onnxruntime: one step per frame, state carried, no allocation.

Design (measured, docs/intent.md): one intra-op and one inter-op thread, sequential
execution (the default thread pool's p99 is milliseconds on a busy 2-core host);
inputs and outputs are preallocated numpy arrays wrapped as OrtValues and bound
once with IO binding; two state buffer sets A and B with two bindings (A -> B and
B -> A), so step k's outputs are step k+1's inputs by switching binding, no copy.
``run_with_iobinding`` gets no RunOptions (it costs ~37 us a call).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Final

import numpy as np
import numpy.typing as npt
import onnxruntime as ort

from hrc.errors import ConfigError
from hrc.robot.intent.model_spec import ModelSpec

FloatArray = npt.NDArray[np.float32]
_FLOAT: Final[str] = "tensor(float)"
_CPU: Final[list[str]] = ["CPUExecutionProvider"]


def session_options() -> ort.SessionOptions:
    """One thread, sequential, all graph optimisations."""
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    return so


def make_session(model: str | Path | bytes) -> ort.InferenceSession:
    """An InferenceSession with ``session_options()`` on the CPU provider."""
    src = model if isinstance(model, bytes) else str(model)
    return ort.InferenceSession(src, sess_options=session_options(), providers=_CPU)


def _check_io(
    actual: list[Any], expected: list[tuple[str, list[int]]], what: str, source: str
) -> None:
    got = [(a.name, list(a.shape), a.type) for a in actual]
    want = [(name, shape, _FLOAT) for name, shape in expected]
    if got != want:
        raise ConfigError(
            f"graph {what} are {got}, the metadata implies {want}", source=source, key=what
        )


class IntentModel:
    """A loaded, validated intent model; use ``step`` once per frame."""

    def __init__(self, session: ort.InferenceSession, spec: ModelSpec) -> None:
        self.session = session
        self.spec = spec
        n_cls = len(spec.classes)
        layers = spec.layers
        ins: list[tuple[str, list[int]]] = [("x", [1, 1, spec.n_features])]
        outs: list[tuple[str, list[int]]] = [("probs", [1, n_cls])]
        for i, h in enumerate(layers):
            ins += [(f"h{i}_in", [1, 1, h]), (f"c{i}_in", [1, 1, h])]
            outs += [(f"h{i}_out", [1, 1, h]), (f"c{i}_out", [1, 1, h])]
        _check_io(session.get_inputs(), ins, "inputs", spec.source)
        _check_io(session.get_outputs(), outs, "outputs", spec.source)

        # OrtValue.ortvalue_from_numpy borrows the array's memory: these lists keep
        # every array alive as long as the bindings that point at it.
        self._x: FloatArray = np.zeros((1, 1, spec.n_features), dtype=np.float32)
        self._x_flat: FloatArray = self._x.reshape(spec.n_features)
        self._probs: FloatArray = np.zeros((1, n_cls), dtype=np.float32)
        self._probs_view: FloatArray = self._probs[0]
        self._states: tuple[list[FloatArray], list[FloatArray]] = (
            [np.zeros((1, 1, h), dtype=np.float32) for h in layers for _ in "hc"],
            [np.zeros((1, 1, h), dtype=np.float32) for h in layers for _ in "hc"],
        )
        x_ort = ort.OrtValue.ortvalue_from_numpy(self._x)
        probs_ort = ort.OrtValue.ortvalue_from_numpy(self._probs)
        state_ort = tuple([ort.OrtValue.ortvalue_from_numpy(a) for a in s] for s in self._states)
        self._ort_values = [x_ort, probs_ort, *state_ort[0], *state_ort[1]]
        names = [f"{s}{i}" for i in range(len(layers)) for s in "hc"]
        self._bindings: list[Any] = []
        for src, dst in ((0, 1), (1, 0)):
            b = session.io_binding()
            b.bind_ortvalue_input("x", x_ort)
            b.bind_ortvalue_output("probs", probs_ort)
            for k, name in enumerate(names):
                b.bind_ortvalue_input(f"{name}_in", state_ort[src][k])
                b.bind_ortvalue_output(f"{name}_out", state_ort[dst][k])
            self._bindings.append(b)
        self._current = 0  # index of the state set holding the latest state

    @classmethod
    def load(cls, path: str | Path) -> IntentModel:
        """Load a model file; ``ConfigError`` if its metadata or graph do not fit."""
        return cls.from_source(path, source=str(path))

    @classmethod
    def from_bytes(cls, data: bytes, *, source: str = "<bytes>") -> IntentModel:
        return cls.from_source(data, source=source)

    @classmethod
    def from_source(cls, model: str | Path | bytes, *, source: str) -> IntentModel:
        try:
            session = make_session(model)
        except Exception as e:  # onnxruntime raises its own untyped errors
            raise ConfigError(f"onnxruntime cannot load the model: {e}", source=source) from e
        props = dict(session.get_modelmeta().custom_metadata_map)
        return cls(session, ModelSpec.from_metadata(props, source=source))

    def reset(self) -> None:
        """Zero the recurrent state (new session, or after a gap)."""
        for s in self._states:
            for a in s:
                a.fill(0.0)
        self._current = 0

    def step(self, features: FloatArray) -> FloatArray:
        """Advance one timestep; probabilities as a view valid until the next step."""
        np.copyto(self._x_flat, features)
        self.session.run_with_iobinding(self._bindings[self._current])
        self._current ^= 1
        return self._probs_view

    def state(self) -> list[tuple[FloatArray, FloatArray]]:
        """Copies of (h, c) per layer, shape (H,)."""
        s = self._states[self._current]
        return [(s[2 * i].ravel().copy(), s[2 * i + 1].ravel().copy()) for i in range(len(s) // 2)]
