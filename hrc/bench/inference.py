"""One LSTM step, state carried: onnxruntime (IO binding / plain run), numpy, torch eager.

All implementations run the same random thesis-sized model (docs/intent.md) on the
same inputs, interleaved round-robin so host noise hits each alike. Needs ``onnx``
to build the model; torch is optional (``train`` extra) and reported as skipped
without it.
"""

from __future__ import annotations

import json
import platform
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import onnxruntime as ort

from hrc.robot.intent.build import build_step_model, permute_gates, random_weights
from hrc.robot.intent.model_spec import THESIS_LAYERS, ModelSpec
from hrc.robot.intent.numpy_lstm import NumpyLstm, StackWeights
from hrc.robot.intent.onnx_model import IntentModel, make_session

FloatArray = npt.NDArray[np.float32]
Stepper = Callable[[FloatArray], FloatArray]
TORCH_SKIPPED = "skipped (torch not installed)"


@dataclass(frozen=True, slots=True)
class Row:
    name: str
    p50_us: float
    p99_us: float
    p999_us: float
    max_diff: float  # max |probs - numpy's| at the end of the run
    ratio_vs_torch: float | None  # torch p50 / this p50
    note: str = ""


@dataclass(frozen=True, slots=True)
class InferenceReport:
    steps: int
    layers: tuple[int, ...]
    n_params: int
    rows: tuple[Row, ...]
    versions: dict[str, str]
    skipped: tuple[str, ...]


def _plain_stepper(data: bytes, n_layers: int) -> Stepper:
    # sess.run with a fresh feed dict each step: the usual way onnxruntime is called.
    sess = make_session(data)
    feeds: dict[str, Any] = {}
    for i in sess.get_inputs():
        feeds[i.name] = np.zeros(i.shape, dtype=np.float32)
    names = [f"{s}{i}" for i in range(n_layers) for s in "hc"]

    def step(x: FloatArray) -> FloatArray:
        feeds["x"] = x.reshape(1, 1, -1)
        out = sess.run(None, feeds)
        for k, name in enumerate(names):
            feeds[f"{name}_in"] = out[1 + k]
        probs: FloatArray = out[0][0]
        return probs

    return step


def _torch_stepper(weights: StackWeights) -> tuple[Stepper, str] | None:
    # torch belongs to the train extra: an optional baseline, imported only here
    # (tests/test_layering.py allows exactly this module besides hrc.train).
    try:
        import torch  # noqa: PLC0415
    except ImportError:
        return None
    torch.set_num_threads(1)
    lstms = []
    for lw in weights.layers:
        m = torch.nn.LSTM(lw.n_inputs, lw.hidden, batch_first=False)
        p = dict(m.named_parameters())
        with torch.no_grad():
            # ONNX gates iofc -> torch ifgo(=ifco); the combined bias goes in bias_ih.
            p["weight_ih_l0"].copy_(torch.from_numpy(permute_gates(lw.w, "iofc", "ifco")))
            p["weight_hh_l0"].copy_(torch.from_numpy(permute_gates(lw.r, "iofc", "ifco")))
            p["bias_ih_l0"].copy_(torch.from_numpy(permute_gates(lw.b, "iofc", "ifco")))
            p["bias_hh_l0"].zero_()
        lstms.append(m.eval())
    dense = torch.nn.Linear(weights.layers[-1].hidden, weights.n_classes)
    with torch.no_grad():
        dense.weight.copy_(torch.from_numpy(weights.dense_w))
        dense.bias.copy_(torch.from_numpy(weights.dense_b))
    state = [(torch.zeros(1, 1, lw.hidden), torch.zeros(1, 1, lw.hidden)) for lw in weights.layers]

    def step(x: FloatArray) -> FloatArray:
        with torch.inference_mode():
            y = torch.from_numpy(x).reshape(1, 1, -1)
            for k, m in enumerate(lstms):
                y, state[k] = m(y, state[k])
            probs = torch.softmax(dense(y[0]), dim=-1)
        out: FloatArray = probs[0].numpy()
        return out

    return step, str(torch.__version__)


def run(
    steps: int = 2000, *, warmup: int = 200, seed: int = 0, block_steps: int = 250
) -> InferenceReport:
    """Time ``steps`` steps of each implementation (after ``warmup``), in turns of
    ``block_steps``; the state is carried from step to step as in the daemon."""
    weights = random_weights(THESIS_LAYERS, seed)
    data = build_step_model(weights, ModelSpec()).SerializeToString()
    model = IntentModel.from_bytes(data, source="bench")
    ref = NumpyLstm(weights)
    impls: dict[str, Stepper] = {
        "onnxruntime io-binding 1 thread": model.step,
        "onnxruntime plain run 1 thread": _plain_stepper(data, len(weights.layers)),
        "numpy": ref.step,
    }
    versions = {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "onnxruntime": ort.__version__,
    }
    skipped: list[str] = []
    torch_impl = _torch_stepper(weights)
    if torch_impl is None:
        skipped.append(f"torch eager: {TORCH_SKIPPED}")
    else:
        impls["torch eager 1 thread"] = torch_impl[0]
        versions["torch"] = torch_impl[1]

    rng = np.random.default_rng(seed + 1)
    xs = rng.normal(size=(warmup + steps, weights.n_inputs)).astype(np.float32)
    times = {name: np.zeros(steps, dtype=np.int64) for name in impls}
    last: dict[str, FloatArray] = {}
    clock = time.perf_counter_ns
    # Blocks of consecutive steps per implementation (as a daemon runs one model),
    # the implementations taking turns block by block so that the host's slow and
    # fast phases fall on all of them alike. Step-by-step interleaving would instead
    # make every implementation run with the others' data in the caches.
    block = max(1, min(block_steps, steps))
    filled = dict.fromkeys(impls, 0)
    for fn in impls.values():  # warm-up, not timed
        for j in range(warmup):
            fn(xs[j])
    j0 = warmup
    while min(filled.values()) < steps:
        for name, fn in impls.items():
            k = filled[name]
            n = min(block, steps - k)
            for j in range(k, k + n):
                x = xs[j0 + j]
                t0 = clock()
                out = fn(x)
                times[name][j] = clock() - t0
                if j == steps - 1:
                    last[name] = out.copy()
            filled[name] = k + n

    pct = {n: np.percentile(t, [50, 99, 99.9]) / 1e3 for n, t in times.items()}
    torch_p50 = pct["torch eager 1 thread"][0] if "torch eager 1 thread" in pct else None
    rows = tuple(
        Row(
            name=n,
            p50_us=float(p[0]),
            p99_us=float(p[1]),
            p999_us=float(p[2]),
            max_diff=float(np.max(np.abs(last[n] - last["numpy"]))),
            ratio_vs_torch=None if torch_p50 is None else float(torch_p50 / p[0]),
        )
        for n, p in pct.items()
    )
    return InferenceReport(
        steps=steps,
        layers=weights.sizes,
        n_params=weights.n_params(),
        rows=rows,
        versions=versions,
        skipped=tuple(skipped),
    )


def format_table(report: InferenceReport) -> str:
    lines = [
        (
            f"LSTM {'-'.join(map(str, report.layers))} ({report.n_params} params), "
            f"one step, state carried, {report.steps} steps"
        ),
        (
            f"{'implementation':34} {'p50 us':>8} {'p99 us':>8} {'p99.9 us':>9} "
            f"{'x torch':>8} {'max diff':>9}"
        ),
    ]
    for r in report.rows:
        ratio = "-" if r.ratio_vs_torch is None else f"{r.ratio_vs_torch:.1f}"
        lines.append(
            f"{r.name:34} {r.p50_us:8.1f} {r.p99_us:8.1f} {r.p999_us:9.1f} "
            f"{ratio:>8} {r.max_diff:9.1e}"
        )
    lines += report.skipped
    lines.append(", ".join(f"{k} {v}" for k, v in report.versions.items()))
    return "\n".join(lines)


def to_json(report: InferenceReport) -> str:
    return json.dumps(asdict(report), indent=2)
