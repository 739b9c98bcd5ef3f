"""Training the intent LSTM on labelled demonstrations (docs/training.md).

* Whole variable-length demonstrations, never padded into the loss: a batch is
  padded only to be packed (``IntentNet``), and the loss is the mean over real
  frames. Long batches run as truncated back-propagation through time: windows
  of ``tbptt_steps`` frames with the LSTM state carried (detached) from one
  window to the next, so each window is one update but the state is the same as
  over the whole sequence. ``tbptt_steps=0`` back-propagates through whole
  sequences.
* Validation is split by demonstration (``groups``), never by frame: frames of
  one demonstration are too alike for a frame split to measure anything.
* Early stopping on the validation loss, keeping the best epoch's weights.
* Normalisation (mean/std per feature) from the training frames only.
* The learning rate can be multiplied by ``lr_decay`` after ``lr_patience``
  epochs without a better monitored loss (``TrainConfig.small``: halved), so a
  run ends converged rather than wherever the last noisy step left it.
* Deterministic for a fixed seed and thread count (``hrc.train.determinism``):
  seeded init and dropout, deterministic algorithms, a seeded shuffle per epoch.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
import torch
from torch import nn

from hrc.errors import ConfigError
from hrc.learn.history import EpochRecord, TrainingHistory
from hrc.learn.sequences import normalisation, normalise
from hrc.robot.intent.features import N_FEATURES
from hrc.robot.intent.model_spec import THESIS_LAYERS
from hrc.robot.intent.numpy_lstm import StackWeights
from hrc.train.determinism import DEFAULT_THREADS, seeded
from hrc.train.net import IntentNet, to_stack_weights
from hrc.train.progress import ProgressBar

FloatArray = npt.NDArray[np.float32]
IntArray = npt.NDArray[np.int64]
#: Keras' count for the thesis network (FIELD-NOTES §1); PyTorch adds 4H per layer.
THESIS_PARAMS_KERAS = 183_155


def thesis_dropouts(n_layers: int) -> tuple[float, ...]:
    """0.2 on the first layer's inputs, 0.3 on every other layer's (thesis Source Code 6)."""
    return (0.2, *(0.3,) * (n_layers - 1))


@dataclass(frozen=True, slots=True)
class TrainConfig:
    """How to train; the defaults are the thesis architecture."""

    sizes: tuple[int, ...] = THESIS_LAYERS
    #: Input dropout per layer; None: the thesis' 0.2 then 0.3.
    dropouts: tuple[float, ...] | None = None
    lr: float = 2e-3
    epochs: int = 60
    patience: int = 10
    #: Sequences per update (the thesis used 1).
    batch_size: int = 4
    #: Truncated-BPTT window in frames (0: whole sequences).
    tbptt_steps: int = 256
    seed: int = 0
    val_fraction: float = 0.2
    grad_clip: float = 1.0
    device: str = "cpu"
    #: Torch threads; results are bit-identical only for the same count.
    threads: int = DEFAULT_THREADS
    threshold: float = 0.9
    #: Learning-rate factor after ``lr_patience`` epochs without improvement (1: constant).
    #: Constant for the thesis model, as the thesis trained it: converged (0.5), it
    #: detected gestures later (median 306 ms against 236 ms; docs/training.md).
    lr_decay: float = 1.0
    lr_patience: int = 3

    def __post_init__(self) -> None:
        if not self.sizes or any(h <= 0 for h in self.sizes):
            raise ConfigError(f"need >= 1 positive layer size, got {self.sizes}", key="sizes")
        if self.dropouts is not None and (
            len(self.dropouts) != len(self.sizes) or any(not 0 <= p < 1 for p in self.dropouts)
        ):
            raise ConfigError("one dropout in [0, 1) per layer", key="dropouts")
        checks: tuple[tuple[str, bool], ...] = (
            ("lr", math.isfinite(self.lr) and self.lr > 0),
            ("epochs", self.epochs >= 1),
            ("patience", self.patience >= 1),
            ("batch_size", self.batch_size >= 1),
            ("tbptt_steps", self.tbptt_steps >= 0),
            ("val_fraction", 0 <= self.val_fraction < 1),
            ("grad_clip", math.isfinite(self.grad_clip) and self.grad_clip > 0),
            ("lr_decay", 0 < self.lr_decay <= 1),
            ("lr_patience", self.lr_patience >= 1),
            ("threads", self.threads >= 1),
            ("threshold", 0 < self.threshold < 1),
            # CPU only: the models are small, and one device keeps runs reproducible.
            ("device", self.device == "cpu"),
        )
        for key, ok in checks:
            if not ok:
                raise ConfigError(f"invalid value {getattr(self, key)!r}", key=key)

    @property
    def layer_dropouts(self) -> tuple[float, ...]:
        return self.dropouts if self.dropouts is not None else thesis_dropouts(len(self.sizes))

    @classmethod
    def small(cls, **overrides: Any) -> TrainConfig:
        """A model that trains in seconds on 2 cores (tests, CI, quick looks)."""
        base: dict[str, Any] = {
            "sizes": (32, 16),
            "dropouts": (0.1, 0.1),
            "lr": 1e-2,
            "epochs": 40,
            "patience": 8,
            "batch_size": 4,
            "tbptt_steps": 128,
            # At lr 1e-2 the last steps are noisy: without the decay the result
            # depended on the last bits of the arithmetic (docs/training.md).
            "lr_decay": 0.5,
        }
        base.update(overrides)
        return cls(**base)

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["dropouts"] = list(self.layer_dropouts)
        d["sizes"] = list(self.sizes)
        return d


@dataclass(eq=False)
class TrainedIntent:
    """A trained model: weights in the ONNX layout, normalisation, history, and the torch net."""

    weights: StackWeights
    classes: tuple[str, ...]
    mean: FloatArray
    std: FloatArray
    history: TrainingHistory
    config: TrainConfig
    net: IntentNet
    #: Indices (into the training call's sequences) of the validation demonstrations.
    val_indices: tuple[int, ...] = field(default=())


def split_groups(
    groups: Sequence[str], val_fraction: float, seed: int
) -> tuple[list[int], list[int]]:
    """Sequence indices for training and validation, whole groups (demonstrations) apart."""
    names = sorted(set(groups))
    rng = np.random.default_rng(seed)
    order = [names[i] for i in rng.permutation(len(names))]
    n_val = 0 if val_fraction == 0 or len(names) < 2 else max(1, round(val_fraction * len(names)))
    val = set(order[:n_val])
    train_idx = [i for i, g in enumerate(groups) if g not in val]
    val_idx = [i for i, g in enumerate(groups) if g in val]
    return train_idx, val_idx


def _padded(
    xs: Sequence[FloatArray], ys: Sequence[IntArray]
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Longest first: x (B, T, F), y (B, T) with -1 past each end, lengths (B,)."""
    order = sorted(range(len(xs)), key=lambda i: -len(xs[i]))
    t_max = len(xs[order[0]])
    x = torch.zeros((len(xs), t_max, N_FEATURES), dtype=torch.float32)
    y = torch.full((len(xs), t_max), -1, dtype=torch.int64)
    for row, i in enumerate(order):
        n = len(xs[i])
        x[row, :n] = torch.from_numpy(xs[i])
        y[row, :n] = torch.from_numpy(ys[i])
    lengths = torch.tensor([len(xs[i]) for i in order], dtype=torch.int64)
    return x, y, lengths


def _windows(t_max: int, tbptt: int) -> list[tuple[int, int]]:
    step = tbptt if tbptt > 0 else t_max
    return [(a, min(a + step, t_max)) for a in range(0, t_max, step)]


def _evaluate(
    net: IntentNet, xs: Sequence[FloatArray], ys: Sequence[IntArray], batch_size: int
) -> tuple[float, float]:
    """Mean frame loss and frame accuracy, whole sequences, no dropout."""
    net.eval()
    loss_sum, correct, frames = 0.0, 0, 0
    with torch.inference_mode():
        for a in range(0, len(xs), batch_size):
            x, y, lengths = _padded(xs[a : a + batch_size], ys[a : a + batch_size])
            logits, _ = net(x, lengths)
            mask = y >= 0
            loss_sum += float(nn.functional.cross_entropy(logits[mask], y[mask], reduction="sum"))
            correct += int((logits[mask].argmax(-1) == y[mask]).sum())
            frames += int(mask.sum())
    net.train()
    return loss_sum / frames, correct / frames


def train_intent(
    sequences: Sequence[tuple[FloatArray, IntArray]],
    classes: Sequence[str],
    groups: Sequence[str],
    config: TrainConfig | None = None,
    *,
    progress: ProgressBar | None = None,
) -> TrainedIntent:
    """Train on ``(raw features (T, 21), class indices (T,))`` per sequence.

    ``groups`` names the demonstration of each sequence (the validation split
    keeps whole demonstrations apart); the result does not depend on the order
    of the demonstrations, only on their names and contents. Raises
    ``ConfigError`` for unusable input.
    """
    cfg = config if config is not None else TrainConfig()
    classes = tuple(classes)
    if len(sequences) != len(groups):
        raise ConfigError(f"{len(sequences)} sequences but {len(groups)} group names")
    if not sequences:
        raise ConfigError("no training sequences")
    for k, (x, y) in enumerate(sequences):
        if x.ndim != 2 or x.shape[1] != N_FEATURES or y.shape != (x.shape[0],) or not len(y):
            raise ConfigError(f"sequence {k}: features {x.shape} and labels {y.shape} do not fit")
        if y.min() < 0 or y.max() >= len(classes):
            raise ConfigError(f"sequence {k}: label index outside 0..{len(classes) - 1}")
    train_idx, val_idx = split_groups(groups, cfg.val_fraction, cfg.seed)
    # By demonstration name (stable: a demo's pieces keep their order), so the order
    # the demonstrations were given in changes neither the normalisation nor the shuffle.
    train_idx.sort(key=lambda i: groups[i])
    val_idx.sort(key=lambda i: groups[i])
    mean, std = normalisation([sequences[i][0] for i in train_idx])
    xs = [normalise(sequences[i][0], mean, std) for i in train_idx]
    ys = [sequences[i][1].astype(np.int64) for i in train_idx]
    vxs = [normalise(sequences[i][0], mean, std) for i in val_idx]
    vys = [sequences[i][1].astype(np.int64) for i in val_idx]

    with seeded(cfg.seed, cfg.threads):
        net = IntentNet(N_FEATURES, cfg.sizes, cfg.layer_dropouts, len(classes))
        fit = _fit(net, (xs, ys), (vxs, vys), cfg, progress)
        net.load_state_dict(fit.best_state)
        net.eval()
    weights = to_stack_weights(net)
    hist = TrainingHistory(
        epochs=tuple(fit.history),
        best_epoch=fit.best_epoch,
        stopped_early=fit.stopped_early,
        classes=classes,
        layers=cfg.sizes,
        n_params_keras=weights.n_params(),
        n_params_torch=net.n_params(),
        train_groups=tuple(sorted({groups[i] for i in train_idx})),
        val_groups=tuple(sorted({groups[i] for i in val_idx})),
        config=cfg.as_dict(),
    )
    return TrainedIntent(weights, classes, mean, std, hist, cfg, net, tuple(val_idx))


@dataclass(eq=False)
class _Fit:
    history: list[EpochRecord]
    best_state: dict[str, torch.Tensor]
    best_epoch: int
    stopped_early: bool


def _fit(
    net: IntentNet,
    train: tuple[list[FloatArray], list[IntArray]],
    val: tuple[list[FloatArray], list[IntArray]],
    cfg: TrainConfig,
    progress: ProgressBar | None,
) -> _Fit:
    """The epochs: the history, the best epoch and its weights, whether it stopped early.

    The monitored loss is the validation loss, or the training loss without
    validation demonstrations; it drives the best epoch, the learning-rate decay
    and early stopping.
    """
    (xs, ys), (vxs, vys) = train, val
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    lr = cfg.lr
    rng = np.random.default_rng(cfg.seed)
    history: list[EpochRecord] = []
    # Epoch 0 (the initial weights) is kept only if no epoch gives a finite loss.
    best_loss, best_state, best_epoch, since_best = math.inf, copy.deepcopy(net.state_dict()), 0, 0
    net.train()
    for epoch in range(1, cfg.epochs + 1):
        t0 = time.perf_counter()
        order = rng.permutation(len(xs)).tolist()
        batches = [order[a : a + cfg.batch_size] for a in range(0, len(order), cfg.batch_size)]
        padded = [_padded([xs[i] for i in b], [ys[i] for i in b]) for b in batches]
        n_updates = sum(len(_windows(x.shape[1], cfg.tbptt_steps)) for x, _, _ in padded)
        if progress is not None:
            progress.start_epoch(epoch, n_updates)
        loss_sum, correct, frames = 0.0, 0, 0
        for x, y, lengths in padded:
            state = None
            for a, b in _windows(x.shape[1], cfg.tbptt_steps):
                k = int((lengths > a).sum())  # sorted longest first: the live rows are a prefix
                win_len = torch.clamp(lengths[:k] - a, max=b - a)
                if state is not None:
                    state = [(h[:, :k].detach(), c[:, :k].detach()) for h, c in state]
                logits, state = net(x[:k, a:b], win_len, state)
                target = y[:k, a:b]
                mask = target >= 0
                loss = nn.functional.cross_entropy(logits[mask], target[mask])
                opt.zero_grad(set_to_none=True)
                loss.backward()  # type: ignore[no-untyped-call]
                nn.utils.clip_grad_norm_(net.parameters(), cfg.grad_clip)
                opt.step()
                n = int(mask.sum())
                loss_sum += float(loss.detach()) * n
                correct += int((logits[mask].argmax(-1) == target[mask]).sum())
                frames += n
                if progress is not None:
                    progress.update(float(loss.detach()))
        val_loss, val_acc = (None, None) if not vxs else _evaluate(net, vxs, vys, cfg.batch_size)
        record = EpochRecord(
            epoch=epoch,
            train_loss=loss_sum / frames,
            val_loss=val_loss,
            train_accuracy=correct / frames,
            val_accuracy=val_acc,
            seconds=time.perf_counter() - t0,
            lr=lr,
        )
        history.append(record)
        score = val_loss if val_loss is not None else record.train_loss
        improved = score < best_loss
        if improved:
            best_loss, best_state, best_epoch = score, copy.deepcopy(net.state_dict()), epoch
            since_best = 0
        else:
            since_best += 1
            if since_best % cfg.lr_patience == 0 and cfg.lr_decay < 1:
                lr *= cfg.lr_decay
                for group in opt.param_groups:
                    group["lr"] = lr
        if progress is not None:
            progress.end_epoch(record, best=improved)
        if since_best >= cfg.patience:
            return _Fit(history, best_state, best_epoch, True)
    return _Fit(history, best_state, best_epoch, False)
