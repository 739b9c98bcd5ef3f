"""``bench promp``: our closed-form ProMP fit against movement_primitives, one run.

The same demonstrations for both (20 x 3000 steps x 7 dims by default, smooth
and varied in timing, amplitude and goal, no padding). movement_primitives'
``ProMP.imitate`` (EM) builds dense (steps*dims)^2 matrices per demonstration,
about 3.5 GB each at 3000 x 7, so it is run on the demonstrations decimated
until its matrices fit ``mp_budget_mb``, with its default tolerance. Measured:
wall time, peak traced memory (tracemalloc sees numpy's buffers), and the RMS
error of each model's mean against the demonstrations' mean on a common
phase grid (each demonstration resampled to it).
"""

from __future__ import annotations

import json
import time
import tracemalloc
from collections.abc import Callable
from typing import Any

import numpy as np
import numpy.typing as npt

from hrc.robot.promp import fit_promp

FloatArray = npt.NDArray[np.float64]
GRID = 500  # common phase grid for the error


def demonstrations(
    n: int = 20, steps: int = 3000, dims: int = 7, seed: int = 0
) -> list[FloatArray]:
    """Smooth, varied demos: a shared shape per dim, per-demo amplitude, goal and
    timing warp, lengths within +-10 % of ``steps``."""
    rng = np.random.default_rng(seed)
    base_f = rng.uniform(0.5, 1.5, size=dims)
    base_a = rng.uniform(0.2, 0.6, size=dims)
    out = []
    for _ in range(n):
        m = int(steps * rng.uniform(0.9, 1.1))
        u = np.linspace(0.0, 1.0, m)
        warp = u + rng.uniform(-0.05, 0.05) * np.sin(np.pi * u)  # timing varies inside
        amp = base_a * rng.uniform(0.9, 1.1, size=dims)
        goal = rng.normal(0.0, 0.03, size=dims)
        y = amp * np.sin(np.pi * base_f * warp[:, None]) + goal * (3 * u**2 - 2 * u**3)[:, None]
        out.append(y)
    return out


def _resample(y: FloatArray, n: int) -> FloatArray:
    u, g = np.linspace(0.0, 1.0, len(y)), np.linspace(0.0, 1.0, n)
    return np.column_stack([np.interp(g, u, y[:, d]) for d in range(y.shape[1])])


def _measure(fn: Callable[[], FloatArray]) -> tuple[FloatArray, float, float]:
    tracemalloc.start()
    t0 = time.perf_counter()
    mean = fn()
    wall = time.perf_counter() - t0
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return mean, wall, peak / 2**20


def _ours(demos: list[FloatArray], n_basis: int) -> FloatArray:
    model = fit_promp(demos, n_basis=n_basis)
    phi = model.basis(np.linspace(0.0, 1.0, GRID))
    w = model.mean_w.reshape(model.dims, model.n_basis)
    out: FloatArray = phi @ w.T
    return out


def _movement_primitives(demos: list[FloatArray], n_basis: int) -> FloatArray:
    from movement_primitives.promp import ProMP  # noqa: PLC0415 (the bench extra)

    p = ProMP(n_dims=demos[0].shape[1], n_weights_per_dim=n_basis)
    ts = [np.linspace(0.0, 1.0, len(d)) for d in demos]
    p.imitate(ts, demos)
    out: FloatArray = np.asarray(p.mean_trajectory(np.linspace(0.0, 1.0, GRID)))
    return out


def run(
    n: int = 20, steps: int = 3000, dims: int = 7, n_basis: int = 15, mp_budget_mb: float = 600.0
) -> dict[str, Any]:
    demos = demonstrations(n, steps, dims)
    target = np.mean([_resample(d, GRID) for d in demos], axis=0)
    rows: list[dict[str, Any]] = []
    repeats = [_measure(lambda: _ours(demos, n_basis)) for _ in range(5)]
    mean, _, peak = repeats[0]
    walls = sorted(r[1] for r in repeats)
    rows.append(
        {
            "name": "hrc closed form (full rate)",
            "steps": int(np.mean([len(d) for d in demos])),
            "wall_ms": 1e3 * walls[len(walls) // 2],
            "peak_mb": peak,
            "rms_rad": float(np.sqrt(np.mean((mean - target) ** 2))),
        }
    )
    try:
        import movement_primitives  # noqa: F401, PLC0415
    except ImportError:
        rows.append({"name": "movement_primitives", "skipped": "not installed (bench extra)"})
    else:
        # Per demo, imitate holds ~4 dense (steps*dims)^2 float64 matrices.
        per_step_mb = 4 * 8 * dims**2 / 2**20
        fit_steps = int(np.sqrt(mp_budget_mb / n / per_step_mb))
        k = max(1, int(np.ceil(steps / max(fit_steps, 2))))
        dec = [d[::k] for d in demos]
        mp_mean, wall, peak = _measure(lambda: _movement_primitives(dec, n_basis))
        rows.append(
            {
                "name": f"movement_primitives imitate (every {k}th step)",
                "steps": int(np.mean([len(d) for d in dec])),
                "wall_ms": 1e3 * wall,
                "peak_mb": peak,
                "rms_rad": float(np.sqrt(np.mean((mp_mean - target) ** 2))),
            }
        )
    return {"demos": n, "steps": steps, "dims": dims, "n_basis": n_basis, "rows": rows}


def format_table(r: dict[str, Any]) -> str:
    lines = [
        (
            f"ProMP fit: {r['demos']} demos x ~{r['steps']} steps x {r['dims']} dims, "
            f"{r['n_basis']} basis functions per dim"
        ),
        f"{'method':<46} {'steps':>6} {'ms':>10} {'peak MB':>9} {'RMS rad':>10}",
    ]
    for row in r["rows"]:
        if "skipped" in row:
            lines.append(f"{row['name']:<46} {row['skipped']}")
            continue
        lines.append(
            f"{row['name']:<46} {row['steps']:>6} {row['wall_ms']:>10.1f} "
            f"{row['peak_mb']:>9.1f} {row['rms_rad']:>10.5f}"
        )
    done = [x for x in r["rows"] if "wall_ms" in x]
    if len(done) == 2:
        a, b = done
        lines.append(
            f"movement_primitives / hrc: {b['wall_ms'] / a['wall_ms']:.0f}x time, "
            f"{b['peak_mb'] / a['peak_mb']:.0f}x memory (on {b['steps']} instead of "
            f"{a['steps']} steps)"
        )
    lines.append("goal: < 50 ms, < 100 MB, RMS <= 0.002 rad against the demonstrations' mean")
    return "\n".join(lines)


def to_json(r: dict[str, Any]) -> str:
    return json.dumps(r, indent=2, sort_keys=True)
