"""The thesis' stacked LSTM in PyTorch, and its weights in and out of the numpy layout.

Layers have different sizes, so each is its own ``nn.LSTM``; variable-length
sequences go through every layer packed (``pack_padded_sequence``), so padding
never enters a recurrence, and the loss is masked to the real frames.

Dropout follows Keras' ``LSTM(dropout=p)``: it drops the *inputs* of a layer
(0.2 for the first, 0.3 for the others in the thesis) with one mask per
sequence for all its timesteps (variational), never the recurrent state.

PyTorch keeps two bias vectors per layer (``bias_ih`` and ``bias_hh``) where
Keras keeps one; they only ever appear as a sum, so the export folds them into
one (``StackWeights.b``) and the parameter counts differ by 4H per layer.
"""

from __future__ import annotations

from typing import cast

import numpy as np
import torch
from torch import nn
from torch.nn.utils.rnn import pack_padded_sequence, pad_packed_sequence

from hrc.robot.intent.build import permute_gates
from hrc.robot.intent.numpy_lstm import LayerWeights, StackWeights

#: PyTorch's gate order (i, f, g, o): g is the cell candidate, "c" in ONNX's naming.
TORCH_GATES = "ifco"
ONNX_GATES = "iofc"

State = list[tuple[torch.Tensor, torch.Tensor]]


class IntentNet(nn.Module):
    """Stacked LSTMs, then Dense logits (softmax lives in the loss / the ONNX graph)."""

    def __init__(
        self, n_inputs: int, sizes: tuple[int, ...], dropouts: tuple[float, ...], n_classes: int
    ) -> None:
        super().__init__()
        if len(dropouts) != len(sizes):
            raise ValueError(f"{len(dropouts)} dropouts for {len(sizes)} layers")
        self.sizes = sizes
        self.dropouts = dropouts
        ins = (n_inputs, *sizes[:-1])
        self.lstms = nn.ModuleList(
            nn.LSTM(i, h, batch_first=True) for i, h in zip(ins, sizes, strict=True)
        )
        # The same modules, typed (ModuleList yields plain Modules to a type checker).
        self.layers: list[nn.LSTM] = [cast(nn.LSTM, m) for m in self.lstms]
        self.dense = nn.Linear(sizes[-1], n_classes)
        self.keras_init()

    def keras_init(self) -> None:
        """Keras' LSTM initialisation, which the thesis trained with: Glorot-uniform
        input weights, orthogonal recurrent weights, zero biases but 1 on the forget
        gate. PyTorch's default U(+-1/sqrt(H)) leaves a deep stack of small layers
        learning far slower (measured on synth-demos folders: the thesis stack at 83 %
        validation frames after 40 epochs with PyTorch's init, 96 % after 5 with this)."""
        with torch.no_grad():
            for lstm in self.layers:
                h = lstm.hidden_size
                w_ih, w_hh = _param(lstm, "weight_ih_l0"), _param(lstm, "weight_hh_l0")
                for g in range(4):  # Keras initialises each gate's block on its own
                    nn.init.xavier_uniform_(w_ih[g * h : (g + 1) * h])
                    nn.init.orthogonal_(w_hh[g * h : (g + 1) * h])
                _param(lstm, "bias_ih_l0").zero_()
                _param(lstm, "bias_hh_l0").zero_()
                _param(lstm, "bias_ih_l0")[h : 2 * h] = 1.0  # forget gate (i, f, g, o)
            nn.init.xavier_uniform_(self.dense.weight)
            self.dense.bias.zero_()

    def forward(
        self, x: torch.Tensor, lengths: torch.Tensor, state: State | None = None
    ) -> tuple[torch.Tensor, State]:
        """Logits ``(B, T, C)`` for padded ``x`` ``(B, T, F)`` and the final state per layer.

        ``lengths`` (CPU int64) must be sorted longest first; rows past a sequence's
        length are padding and come out as zeros.
        """
        total = x.shape[1]
        out_state: State = []
        h_seq = x
        for k, lstm in enumerate(self.layers):
            p = self.dropouts[k]
            if self.training and p > 0:
                keep = torch.full((h_seq.shape[0], 1, h_seq.shape[2]), 1.0 - p)
                h_seq = h_seq * torch.bernoulli(keep) / (1.0 - p)
            packed = pack_padded_sequence(h_seq, lengths, batch_first=True, enforce_sorted=True)
            y, (h, c) = lstm(packed, None if state is None else state[k])
            h_seq, _ = pad_packed_sequence(y, batch_first=True, total_length=total)
            out_state.append((h, c))
        return self.dense(h_seq), out_state

    def n_params(self) -> int:
        return sum(int(p.numel()) for p in self.parameters())


def _param(lstm: nn.LSTM, name: str) -> torch.Tensor:
    """One of a single-layer LSTM's tensors (``weight_ih_l0`` ...), typed."""
    t = getattr(lstm, name)
    if not isinstance(t, torch.Tensor):
        raise TypeError(f"{name} is not a tensor")
    return t


def to_stack_weights(net: IntentNet) -> StackWeights:
    """The numpy/ONNX layout: gates reordered to i, o, f, c and the two biases summed."""

    def arr(t: torch.Tensor) -> np.ndarray:
        return np.ascontiguousarray(t.detach().cpu().numpy().astype(np.float32))

    layers = []
    for lstm in net.layers:
        w, r = arr(_param(lstm, "weight_ih_l0")), arr(_param(lstm, "weight_hh_l0"))
        b = arr(_param(lstm, "bias_ih_l0")) + arr(_param(lstm, "bias_hh_l0"))
        layers.append(
            LayerWeights(
                w=permute_gates(w, TORCH_GATES, ONNX_GATES),
                r=permute_gates(r, TORCH_GATES, ONNX_GATES),
                b=permute_gates(b, TORCH_GATES, ONNX_GATES),
            )
        )
    return StackWeights(
        layers=tuple(layers), dense_w=arr(net.dense.weight), dense_b=arr(net.dense.bias)
    )


def from_stack_weights(
    weights: StackWeights, dropouts: tuple[float, ...] | None = None
) -> IntentNet:
    """An ``IntentNet`` holding ``weights`` (the folded bias in ``bias_ih``, ``bias_hh`` zero)."""
    sizes = weights.sizes
    net = IntentNet(
        weights.n_inputs,
        sizes,
        dropouts if dropouts is not None else (0.0,) * len(sizes),
        weights.n_classes,
    )
    with torch.no_grad():
        for lstm, lw in zip(net.layers, weights.layers, strict=True):
            _param(lstm, "weight_ih_l0").copy_(
                torch.from_numpy(permute_gates(lw.w, ONNX_GATES, TORCH_GATES))
            )
            _param(lstm, "weight_hh_l0").copy_(
                torch.from_numpy(permute_gates(lw.r, ONNX_GATES, TORCH_GATES))
            )
            _param(lstm, "bias_ih_l0").copy_(
                torch.from_numpy(permute_gates(lw.b, ONNX_GATES, TORCH_GATES))
            )
            _param(lstm, "bias_hh_l0").zero_()
        net.dense.weight.copy_(torch.from_numpy(weights.dense_w))
        net.dense.bias.copy_(torch.from_numpy(weights.dense_b))
    return net


def whole_sequence_probs(net: IntentNet, x: np.ndarray) -> np.ndarray:
    """Softmax outputs ``(T, C)`` of one normalised sequence ``(T, F)``, state from zero."""
    was = net.training
    net.eval()
    try:
        with torch.inference_mode():
            xt = torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32))[None]
            logits, _ = net(xt, torch.tensor([x.shape[0]], dtype=torch.int64))
            return np.asarray(torch.softmax(logits[0], dim=-1).numpy(), dtype=np.float32)
    finally:
        net.train(was)
