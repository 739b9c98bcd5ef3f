"""The intent LSTM's one-step forward pass in plain numpy.

The reference implementation that onnxruntime is checked against, and a
benchmark baseline. Weights use ONNX's layout: per layer ``w`` (4H, in),
``r`` (4H, H) and one combined bias ``b`` (4H,) = ONNX Wb + Rb, gates in ONNX
order i, o, f, c. Every intermediate lives in a preallocated buffer.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float32]


@dataclass(frozen=True, slots=True, eq=False)
class LayerWeights:
    """One LSTM layer, ONNX gate order (i, o, f, c), float32."""

    w: FloatArray
    r: FloatArray
    b: FloatArray

    @property
    def hidden(self) -> int:
        return int(self.r.shape[1])

    @property
    def n_inputs(self) -> int:
        return int(self.w.shape[1])

    def __post_init__(self) -> None:
        h = self.r.shape[1]
        if self.w.shape[0] != 4 * h or self.r.shape != (4 * h, h) or self.b.shape != (4 * h,):
            raise ValueError(
                f"layer shapes w{self.w.shape} r{self.r.shape} b{self.b.shape} "
                "do not match (4H, in), (4H, H), (4H,)"
            )


@dataclass(frozen=True, slots=True, eq=False)
class StackWeights:
    """A stack of LSTM layers then Dense (``dense_w`` (classes, H_last), ``dense_b``)."""

    layers: tuple[LayerWeights, ...]
    dense_w: FloatArray
    dense_b: FloatArray

    def __post_init__(self) -> None:
        if not self.layers:
            raise ValueError("need at least one LSTM layer")
        for prev, nxt in zip(self.layers, self.layers[1:], strict=False):
            if nxt.n_inputs != prev.hidden:
                raise ValueError(f"layer of {nxt.n_inputs} inputs follows one of {prev.hidden}")
        if self.dense_w.shape != (self.dense_b.shape[0], self.layers[-1].hidden):
            raise ValueError(f"dense_w {self.dense_w.shape} does not fit the last layer")

    @property
    def sizes(self) -> tuple[int, ...]:
        return tuple(layer.hidden for layer in self.layers)

    @property
    def n_inputs(self) -> int:
        return self.layers[0].n_inputs

    @property
    def n_classes(self) -> int:
        return int(self.dense_b.shape[0])

    def n_params(self) -> int:
        """Trainable parameters counted like Keras (one bias per gate)."""
        total = sum(lw.w.size + lw.r.size + lw.b.size for lw in self.layers)
        return int(total + self.dense_w.size + self.dense_b.size)


def _sigmoid_(a: FloatArray) -> None:
    # sigmoid(x) = (1 + tanh(x / 2)) / 2: no overflow warning for large |x|, all in place.
    a *= 0.5
    np.tanh(a, out=a)
    a += 1.0
    a *= 0.5


class NumpyLstm:
    """Stateful one-step inference; ``step`` returns a view of a preallocated array."""

    def __init__(self, weights: StackWeights) -> None:
        self.weights = weights
        self._h = [np.zeros(lw.hidden, dtype=np.float32) for lw in weights.layers]
        self._c = [np.zeros(lw.hidden, dtype=np.float32) for lw in weights.layers]
        self._gates = [np.zeros(4 * lw.hidden, dtype=np.float32) for lw in weights.layers]
        self._rec = [np.zeros(4 * lw.hidden, dtype=np.float32) for lw in weights.layers]
        self._tmp = [np.zeros(lw.hidden, dtype=np.float32) for lw in weights.layers]
        self._x = np.zeros(weights.n_inputs, dtype=np.float32)
        self._logits = np.zeros(weights.n_classes, dtype=np.float32)

    def reset(self) -> None:
        """Zero every layer's hidden and cell state."""
        for a in (*self._h, *self._c):
            a.fill(0.0)

    def state(self) -> list[tuple[FloatArray, FloatArray]]:
        """Copies of (h, c) per layer."""
        return [(h.copy(), c.copy()) for h, c in zip(self._h, self._c, strict=True)]

    def step(self, features: FloatArray) -> FloatArray:
        """Advance one timestep; softmax probabilities (a view, valid until the next step)."""
        np.copyto(self._x, features)
        x: FloatArray = self._x
        for k, lw in enumerate(self.weights.layers):
            hid = lw.hidden
            g, rec, h, c, tmp = self._gates[k], self._rec[k], self._h[k], self._c[k], self._tmp[k]
            np.dot(lw.w, x, out=g)
            np.dot(lw.r, h, out=rec)
            g += rec
            g += lw.b
            _sigmoid_(g[: 3 * hid])  # i, o, f
            np.tanh(g[3 * hid :], out=g[3 * hid :])  # c~
            i, o, f, ct = g[:hid], g[hid : 2 * hid], g[2 * hid : 3 * hid], g[3 * hid :]
            c *= f
            np.multiply(i, ct, out=tmp)
            c += tmp
            np.tanh(c, out=h)
            h *= o
            x = h
        logits = self._logits
        np.dot(self.weights.dense_w, x, out=logits)
        logits += self.weights.dense_b
        logits -= logits.max()
        np.exp(logits, out=logits)
        logits /= logits.sum()
        return logits
