"""Export a trained model as the daemon's one-step stateful ONNX model, and prove it.

The graph is built by ``hrc.robot.intent.build`` from the trained weights in the
ONNX layout (explicit ``h{i}``/``c{i}`` inputs and outputs), with the metadata
the daemon checks at load time: classes, feature spec version, layers, the
training set's mean/std and the default threshold. Then every held-out sequence
runs step by step through onnxruntime (``IntentModel.step``, the daemon's code)
and whole through PyTorch; if any probability differs by more than ``tolerance``
the file is removed and ``ExportError`` raised: a model that does not compute
what was trained never reaches the robot.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from hrc.errors import HrcError
from hrc.learn.history import history_path
from hrc.learn.sequences import normalise
from hrc.robot.intent.build import save_model
from hrc.robot.intent.model_spec import DEFAULT_MAX_PRESSURE, ModelSpec
from hrc.robot.intent.onnx_model import IntentModel
from hrc.train.intent import TrainedIntent
from hrc.train.net import whole_sequence_probs

FloatArray = npt.NDArray[np.float32]
TOLERANCE = 1e-5


class ExportError(HrcError):
    """The exported model does not reproduce the trained one."""


@dataclass(frozen=True, slots=True)
class ExportReport:
    path: Path
    history_path: Path
    spec: ModelSpec
    n_sequences: int
    n_steps: int
    max_abs_diff: float
    tolerance: float


def step_probs(model: IntentModel, x: FloatArray) -> FloatArray:
    """Probabilities ``(T, C)`` of one normalised sequence, one ``step`` per row from zero."""
    model.reset()
    out = np.empty((x.shape[0], len(model.spec.classes)), dtype=np.float32)
    for k in range(x.shape[0]):
        out[k] = model.step(x[k])
    return out


def export_intent(
    trained: TrainedIntent,
    path: str | Path,
    *,
    held_out: Sequence[FloatArray],
    tolerance: float = TOLERANCE,
    threshold: float | None = None,
    max_pressure: float | None = None,
) -> ExportReport:
    """Write ``path`` (+ its ``.history.json``) and check it on ``held_out`` raw sequences."""
    if not held_out:
        raise ExportError("no held-out sequences to check the exported model on")
    p = Path(path)
    spec = ModelSpec(
        classes=trained.classes,
        layers=trained.weights.sizes,
        mean=tuple(float(v) for v in trained.mean),
        std=tuple(float(v) for v in trained.std),
        threshold=trained.config.threshold if threshold is None else threshold,
        # The training demonstrations' largest pressure (explanations normalise by it).
        max_pressure=DEFAULT_MAX_PRESSURE if max_pressure is None else max_pressure,
        source=str(p),
    )
    save_model(p, trained.weights, spec)
    worst, steps = 0.0, 0
    try:
        model = IntentModel.load(p)
        for raw in held_out:
            x = normalise(raw, trained.mean, trained.std)
            onnx_p, torch_p = step_probs(model, x), whole_sequence_probs(trained.net, x)
            diff = float(np.max(np.abs(onnx_p - torch_p)))
            worst = max(worst, diff)
            steps += x.shape[0]
    except BaseException:
        p.unlink(missing_ok=True)
        raise
    if not worst <= tolerance:  # also catches NaN
        p.unlink(missing_ok=True)
        raise ExportError(
            f"ONNX step-by-step outputs differ from PyTorch's whole-sequence outputs by "
            f"{worst:.3g} (> {tolerance:g}) over {len(held_out)} held-out sequences; "
            f"{p} was not kept"
        )
    hp = trained.history.save(p)
    assert hp == history_path(p)
    return ExportReport(p, hp, spec, len(held_out), steps, worst, tolerance)
