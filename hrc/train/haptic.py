"""The embodied haptic model of Edmonds et al. 2019 (seed Text S2.2, Tables S2-S5), trained
and exported to ONNX (docs/planner.md).

Three MLPs:

* autoencoder (Table S2) on the human post-condition (20 values: 5 glove pressures,
  15 fingertip coordinates): ``d-64-16-8-16-64-d`` with ReLU between layers; the
  8-value code is the human embedding;
* embodiment map (Table S3), robot haptic state -> embedding, with two input
  branches as in the table: the arm (6 joints + 6 torques) and the gripper
  (position + current), each ``Linear(., 128)`` + ReLU, concatenated, ``Linear(256, 8)``;
* action predictor (Table S4), (embedding, previous action one-hot) -> next action,
  same two-branch shape with 64 units, outputs ``(*actions, <end>)``.

Two-step training (Text S2.2, Table S5: lr 5e-5 for both, batch 16, 150 epochs,
balance beta = 1): first the autoencoder on reconstruction; then, with the
encoder frozen, the embodiment map (MSE to the human embedding of the same
action's post-condition) and the action predictor (cross-entropy on the
ground-truth next action, fed the human embedding) jointly, loss = CE + beta MSE.
At run time the predictor is fed the robot's mapped embedding; the exported
graph is robot state -> map -> predictor, with the input standardisation inside.

Samples: one per demonstrated action (its post-conditions, the action as
"previous", the next action or ``<end>`` as the target). Deterministic for a
fixed seed. The ONNX graph is written with the ``onnx`` helper API (no exporter
dependency), then every held-out sample runs through onnxruntime and PyTorch;
a difference over ``tolerance`` removes the file and raises ``ExportError``.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Final, TextIO

import numpy as np
import numpy.typing as npt
import onnx
import torch
from onnx import TensorProto, helper, numpy_helper
from torch import nn

from hrc.demos.actions import (
    ARM_SLICE,
    GRIPPER_SLICE,
    N_HUMAN_POST,
    N_ROBOT_HAPTIC,
    check_actions,
    human_postcondition,
    read_actions,
)
from hrc.demos.format import read_demos
from hrc.errors import ConfigError, HrcError
from hrc.plan.haptic_spec import (
    INPUT_PREVIOUS,
    INPUT_ROBOT,
    OUTPUT_EMBEDDING,
    OUTPUT_PROBS,
    HapticSpec,
)

F32 = npt.NDArray[np.float32]
OPSET: Final = 17
IR_VERSION: Final = 8
TOLERANCE: Final = 1e-5
_STD_FLOOR: Final = 1e-6  # a constant column (torques on the sim arm) is not divided by 0


class ExportError(HrcError):
    """The exported model does not reproduce the trained one."""


@dataclass(frozen=True, slots=True)
class HapticConfig:
    """Architecture and training; the defaults are the seed's Tables S2-S5."""

    ae_hidden: tuple[int, int] = (64, 16)
    embedding: int = 8
    map_hidden: int = 128
    predictor_hidden: int = 64
    ae_lr: float = 5e-5
    lr: float = 5e-5
    beta: float = 1.0
    batch_size: int = 16
    epochs: int = 150
    seed: int = 0
    val_fraction: float = 0.2
    threads: int = 2

    def __post_init__(self) -> None:
        ints = (*self.ae_hidden, self.embedding, self.map_hidden, self.predictor_hidden,
                self.batch_size, self.epochs, self.threads)
        if any(v < 1 for v in ints):
            raise ConfigError("sizes, batch_size, epochs and threads must be >= 1")
        for name in ("ae_lr", "lr"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"must be a finite number > 0, got {v}", key=name)
        if not (math.isfinite(self.beta) and self.beta >= 0):
            raise ConfigError(f"must be >= 0, got {self.beta}", key="beta")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ConfigError(f"must be in [0, 1), got {self.val_fraction}", key="val_fraction")


@dataclass(frozen=True, eq=False)
class HapticData:
    """One row per demonstrated action. ``prev`` / ``target`` index ``actions`` /
    ``(*actions, <end>)``; ``group`` is the demonstration (for the validation split)."""

    actions: tuple[str, ...]
    human: F32  # (N, 20)
    robot: F32  # (N, 14)
    prev: npt.NDArray[np.int64]
    target: npt.NDArray[np.int64]
    group: npt.NDArray[np.int64]

    def __len__(self) -> int:
        return len(self.target)

    def subset(self, idx: npt.NDArray[np.int64]) -> HapticData:
        return HapticData(self.actions, self.human[idx], self.robot[idx], self.prev[idx],
                          self.target[idx], self.group[idx])


def load_haptic_data(paths: Sequence[str | Path], actions: Sequence[str]) -> HapticData:
    """Samples from task demonstration folders (each with ``actions.csv``)."""
    acts = tuple(actions)
    human, robot, prev, target, group = [], [], [], [], []
    for g, demo in enumerate(read_demos(paths)):
        assert demo.path is not None
        recs = read_actions(demo.path)
        check_actions(demo, recs)
        for rec in recs:
            if rec.label not in acts:
                raise ConfigError(f"action {rec.label!r} is not one of {acts}",
                                  source=str(demo.path))
        for i, rec in enumerate(recs):
            human.append(human_postcondition(demo, rec.end_row))
            robot.append(rec.robot)
            prev.append(acts.index(rec.label))
            target.append(acts.index(recs[i + 1].label) if i + 1 < len(recs) else len(acts))
            group.append(g)
    if not target:
        raise ConfigError("no demonstrated actions to train on")
    return HapticData(acts, np.asarray(human, np.float32), np.asarray(robot, np.float32),
                      np.asarray(prev, np.int64), np.asarray(target, np.int64),
                      np.asarray(group, np.int64))


# -- networks ---------------------------------------------------------------------------


class Standardise(nn.Module):
    def __init__(self, mean: F32, std: F32) -> None:
        super().__init__()
        self.mean: torch.Tensor
        self.std: torch.Tensor
        self.register_buffer("mean", torch.from_numpy(mean.copy()))
        self.register_buffer("std", torch.from_numpy(std.copy()))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / self.std


class Autoencoder(nn.Module):
    """Table S2: d-64-16-8-16-64-d, ReLU between layers; ``encode`` gives the 8-value code."""

    def __init__(self, d: int, hidden: tuple[int, int], embedding: int) -> None:
        super().__init__()
        h1, h2 = hidden
        self.encoder = nn.Sequential(nn.Linear(d, h1), nn.ReLU(), nn.Linear(h1, h2), nn.ReLU(),
                                     nn.Linear(h2, embedding))
        self.decoder = nn.Sequential(nn.ReLU(), nn.Linear(embedding, h2), nn.ReLU(),
                                     nn.Linear(h2, h1), nn.ReLU(), nn.Linear(h1, d))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out: torch.Tensor = self.decoder(self.encoder(x))
        return out


class TwoBranch(nn.Module):
    """Tables S3/S4: two inputs, each Linear + ReLU, concatenated, then one Linear."""

    def __init__(self, d_a: int, d_b: int, hidden: int, out: int) -> None:
        super().__init__()
        self.a = nn.Linear(d_a, hidden)
        self.b = nn.Linear(d_b, hidden)
        self.out = nn.Linear(2 * hidden, out)

    def forward(self, xa: torch.Tensor, xb: torch.Tensor) -> torch.Tensor:
        h = torch.cat([torch.relu(self.a(xa)), torch.relu(self.b(xb))], dim=-1)
        out: torch.Tensor = self.out(h)
        return out


class HapticNet(nn.Module):
    """Everything the robot runs: robot state -> embedding -> next-action logits."""

    def __init__(self, n_actions: int, cfg: HapticConfig, norm: dict[str, F32]) -> None:
        super().__init__()
        self.n_actions = n_actions
        self.human_norm = Standardise(norm["human_mean"], norm["human_std"])
        self.robot_norm = Standardise(norm["robot_mean"], norm["robot_std"])
        self.ae = Autoencoder(N_HUMAN_POST, cfg.ae_hidden, cfg.embedding)
        n_arm = ARM_SLICE.stop - ARM_SLICE.start
        n_grip = GRIPPER_SLICE.stop - GRIPPER_SLICE.start
        self.embodiment = TwoBranch(n_arm, n_grip, cfg.map_hidden, cfg.embedding)
        self.predictor = TwoBranch(cfg.embedding, n_actions, cfg.predictor_hidden,
                                   n_actions + 1)

    def human_embedding(self, human: torch.Tensor) -> torch.Tensor:
        out: torch.Tensor = self.ae.encoder(self.human_norm(human))
        return out

    def robot_embedding(self, robot: torch.Tensor) -> torch.Tensor:
        r = self.robot_norm(robot)
        return self.embodiment(r[:, ARM_SLICE], r[:, GRIPPER_SLICE])  # type: ignore[no-any-return]

    def forward(self, robot: torch.Tensor, prev: torch.Tensor) -> tuple[torch.Tensor,
                                                                        torch.Tensor]:
        z = self.robot_embedding(robot)
        return z, torch.softmax(self.predictor(z, prev), dim=-1)


# -- training ---------------------------------------------------------------------------


@dataclass(frozen=True)
class HapticReport:
    """What training measured (also stored in the ONNX metadata summary)."""

    n_train: int
    n_val: int
    ae_loss: float
    map_loss: float
    train_accuracy: float
    val_accuracy: float | None  # the robot path: map -> predictor, on held-out demos
    seconds: float


@dataclass(frozen=True, eq=False)
class TrainedHaptic:
    net: HapticNet
    actions: tuple[str, ...]
    config: HapticConfig
    report: HapticReport
    val: HapticData


def _norm(x: F32) -> tuple[F32, F32]:
    mean = x.mean(axis=0).astype(np.float32)
    std = x.std(axis=0).astype(np.float32)
    return mean, np.where(std < _STD_FLOOR, 1.0, std).astype(np.float32)


def _split(data: HapticData, cfg: HapticConfig) -> tuple[HapticData, HapticData]:
    groups = np.unique(data.group)
    n_val = round(len(groups) * cfg.val_fraction)
    if n_val == 0 or n_val == len(groups):
        return data, data.subset(np.zeros(0, np.int64))
    perm = np.random.default_rng(cfg.seed).permutation(groups)
    val = np.isin(data.group, perm[:n_val])
    return data.subset(np.flatnonzero(~val)), data.subset(np.flatnonzero(val))


def _batches(n: int, size: int, rng: np.random.Generator) -> list[npt.NDArray[np.int64]]:
    perm = rng.permutation(n)
    return [perm[i : i + size] for i in range(0, n, size)]


def _accuracy(net: HapticNet, d: HapticData) -> float:
    with torch.no_grad():
        _, p = net(torch.from_numpy(d.robot), _one_hot(d.prev, net.n_actions))
    return float((p.argmax(dim=1).numpy() == d.target).mean())


def _one_hot(idx: npt.NDArray[np.int64], n: int) -> torch.Tensor:
    out = torch.zeros((len(idx), n), dtype=torch.float32)
    out[torch.arange(len(idx)), torch.from_numpy(idx)] = 1.0
    return out


def train_haptic(
    data: HapticData, config: HapticConfig | None = None, *, progress: TextIO | None = None
) -> TrainedHaptic:
    """The seed's two-step training (module docstring)."""
    cfg = config or HapticConfig()
    t0 = time.perf_counter()
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(cfg.threads)
    torch.use_deterministic_algorithms(True)
    train, val = _split(data, cfg)
    hm, hs = _norm(train.human)
    rm, rs = _norm(train.robot)
    norm = {"human_mean": hm, "human_std": hs, "robot_mean": rm, "robot_std": rs}
    n_act = len(data.actions)
    net = HapticNet(n_act, cfg, norm)
    rng = np.random.default_rng(cfg.seed)
    human = torch.from_numpy(train.human)
    robot = torch.from_numpy(train.robot)
    prev = _one_hot(train.prev, n_act)
    target = torch.from_numpy(train.target)

    # Step 1: the autoencoder reconstructs the (standardised) human post-condition.
    opt = torch.optim.Adam(net.ae.parameters(), lr=cfg.ae_lr)
    ae_loss = math.nan
    for epoch in range(cfg.epochs):
        total = 0.0
        for b in _batches(len(train), cfg.batch_size, rng):
            x = net.human_norm(human[b])
            loss = nn.functional.mse_loss(net.ae(x), x)
            opt.zero_grad()
            loss.backward()  # type: ignore[no-untyped-call]
            opt.step()
            total += loss.item() * len(b)
        ae_loss = total / len(train)
        _progress(progress, "autoencoder", epoch, cfg.epochs, f"mse {ae_loss:.4f}")

    # Step 2: embodiment map and action predictor jointly, the encoder frozen.
    for p in net.ae.parameters():
        p.requires_grad_(False)
    with torch.no_grad():
        z_human = net.human_embedding(human)
    params = [*net.embodiment.parameters(), *net.predictor.parameters()]
    opt = torch.optim.Adam(params, lr=cfg.lr)
    map_loss = math.nan
    for epoch in range(cfg.epochs):
        total_map = 0.0
        for b in _batches(len(train), cfg.batch_size, rng):
            ce = nn.functional.cross_entropy(net.predictor(z_human[b], prev[b]), target[b])
            mse = nn.functional.mse_loss(net.robot_embedding(robot[b]), z_human[b])
            loss = ce + cfg.beta * mse
            opt.zero_grad()
            loss.backward()  # type: ignore[no-untyped-call]
            opt.step()
            total_map += mse.item() * len(b)
        map_loss = total_map / len(train)
        _progress(progress, "map+predictor", epoch, cfg.epochs, f"map mse {map_loss:.4f}")
    net.eval()
    report = HapticReport(
        n_train=len(train),
        n_val=len(val),
        ae_loss=ae_loss,
        map_loss=map_loss,
        train_accuracy=_accuracy(net, train),
        val_accuracy=_accuracy(net, val) if len(val) else None,
        seconds=time.perf_counter() - t0,
    )
    return TrainedHaptic(net, data.actions, cfg, report, val if len(val) else train)


def _progress(stream: TextIO | None, what: str, epoch: int, epochs: int, text: str) -> None:
    if stream is not None and (epoch + 1 == epochs or (epoch + 1) % 25 == 0):
        stream.write(f"{what} epoch {epoch + 1}/{epochs} {text}\n")
        stream.flush()


# -- ONNX -------------------------------------------------------------------------------


def _w(net: nn.Linear) -> tuple[F32, F32]:
    return (net.weight.detach().numpy().T.astype(np.float32).copy(),
            net.bias.detach().numpy().astype(np.float32).copy())


def build_onnx(trained: TrainedHaptic) -> onnx.ModelProto:
    """robot[1,14], previous[1,A] -> embedding[1,E], probs[1,A+1]; standardisation inside."""
    net = trained.net
    n_act = len(trained.actions)
    emb = trained.config.embedding
    inits: list[onnx.TensorProto] = []

    def const(name: str, a: npt.NDArray[np.generic]) -> str:
        inits.append(numpy_helper.from_array(np.asarray(a), name))
        return name

    nodes: list[onnx.NodeProto] = []
    mean = net.robot_norm.mean.numpy()
    std = net.robot_norm.std.numpy()
    nodes += [
        helper.make_node("Sub", [INPUT_ROBOT, const("r_mean", mean)], ["r0"]),
        helper.make_node("Div", ["r0", const("r_std", std)], ["r"]),
    ]
    for name, sl in (("arm", ARM_SLICE), ("grip", GRIPPER_SLICE)):
        nodes.append(helper.make_node(
            "Slice",
            ["r", const(f"{name}_lo", np.array([sl.start], np.int64)),
             const(f"{name}_hi", np.array([sl.stop], np.int64)),
             const(f"{name}_ax", np.array([1], np.int64))],
            [name],
        ))

    def two_branch(prefix: str, tb: TwoBranch, xa: str, xb: str, out: str) -> None:
        for part, x in (("a", xa), ("b", xb)):
            w, b = _w(getattr(tb, part))
            nodes.extend([
                helper.make_node("Gemm", [x, const(f"{prefix}_{part}_w", w),
                                          const(f"{prefix}_{part}_b", b)], [f"{prefix}_{part}_l"]),
                helper.make_node("Relu", [f"{prefix}_{part}_l"], [f"{prefix}_{part}_h"]),
            ])
        nodes.append(helper.make_node("Concat", [f"{prefix}_a_h", f"{prefix}_b_h"],
                                      [f"{prefix}_h"], axis=1))
        w, b = _w(tb.out)
        nodes.append(helper.make_node("Gemm", [f"{prefix}_h", const(f"{prefix}_o_w", w),
                                               const(f"{prefix}_o_b", b)], [out]))

    two_branch("map", net.embodiment, "arm", "grip", OUTPUT_EMBEDDING)
    two_branch("pred", net.predictor, OUTPUT_EMBEDDING, INPUT_PREVIOUS, "logits")
    nodes.append(helper.make_node("Softmax", ["logits"], [OUTPUT_PROBS], axis=1))
    f = TensorProto.FLOAT
    graph = helper.make_graph(
        nodes, "hrc_haptic",
        [helper.make_tensor_value_info(INPUT_ROBOT, f, [1, N_ROBOT_HAPTIC]),
         helper.make_tensor_value_info(INPUT_PREVIOUS, f, [1, n_act])],
        [helper.make_tensor_value_info(OUTPUT_EMBEDDING, f, [1, emb]),
         helper.make_tensor_value_info(OUTPUT_PROBS, f, [1, n_act + 1])],
        initializer=inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)],
                              producer_name="hrc.train.haptic")
    model.ir_version = IR_VERSION
    summary = json.dumps({"config": asdict(trained.config), "report": asdict(trained.report)})
    helper.set_model_props(model, HapticSpec(trained.actions, emb, summary=summary).to_metadata())
    onnx.checker.check_model(model)
    return model


@dataclass(frozen=True, slots=True)
class HapticExport:
    path: Path
    n_checked: int
    max_abs_diff: float


def export_haptic(
    trained: TrainedHaptic, path: str | Path, *, tolerance: float = TOLERANCE
) -> HapticExport:
    """Write the ONNX model and prove it on the held-out samples (module docstring)."""
    from hrc.plan.haptic_model import HapticModel  # noqa: PLC0415 (onnxruntime: only here)

    p = Path(path)
    onnx.save(build_onnx(trained), str(p))
    val = trained.val
    worst = 0.0
    try:
        model = HapticModel.load(p)
        with torch.no_grad():
            _, ref = trained.net(torch.from_numpy(val.robot), _one_hot(val.prev, len(val.actions)))
        for i in range(len(val)):
            got = model.predict(val.robot[i], trained.actions[int(val.prev[i])])
            worst = max(worst, float(np.max(np.abs(got - ref[i].numpy()))))
    except BaseException:
        p.unlink(missing_ok=True)
        raise
    if not worst <= tolerance:  # also catches NaN
        p.unlink(missing_ok=True)
        raise ExportError(f"ONNX outputs differ from PyTorch's by {worst:.3g} (> {tolerance:g}) "
                          f"over {len(val)} held-out samples; {p} was not kept")
    return HapticExport(p, len(val), worst)
