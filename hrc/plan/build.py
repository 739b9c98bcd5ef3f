"""Build a planner task from task demonstrations: ProMPs per action, the haptic model,
the grammar and ``task.json`` (``hrc-robot build-task``, docs/planner.md).

Per action, its ProMP is fitted on the robot rows of every demonstrated
occurrence, except attempts the demonstration immediately repeated (a missed
grasp): a ProMP is the skill as it should go; the failures are evidence for the
haptic model, which is trained on every action (``hrc.train.haptic``: this
module needs the ``train`` extra for that step, imported only then).
"""

from __future__ import annotations

import shutil
import tempfile
from dataclasses import asdict
from pathlib import Path
from typing import Any, Final, TextIO

import numpy as np
import numpy.typing as npt

from hrc.demos.actions import check_actions, read_actions
from hrc.demos.format import read_demos
from hrc.demos.synth_task import TaskSynthOptions, synth_task_demo, synth_task_demos
from hrc.errors import ConfigError
from hrc.gep import load_grammar
from hrc.plan.task import write_manifest
from hrc.robot.promp import fit_promp

FloatArray = npt.NDArray[np.float64]

HANDOVER_GRAMMAR: Final = """\
# Hand-over task grammar: grab the object (a missed grasp is grabbed again),
# lift it, move it over the place spot, place it. Actions are ProMPs
# (grab.promp, ...); the haptic model says when a grasp missed.
%classes grab lift move place
HANDOVER -> GRASP 'lift' 'move' 'place' [1.0]
GRASP -> 'grab' [0.8] | 'grab' GRASP [0.2]
"""
TASKS: Final = ("handover",)
#: build-task's learning rate for both training steps. The seed's 5e-5 (Table S5, the
#: ``HapticConfig`` default) underfits our ~250 samples in 150 epochs: measured on 60
#: demos, validation accuracy 0.94 but p(grab again) <= 0.4 after a missed grasp, too
#: weak to beat the grammar's 0.8 for lift; 5e-4 reaches 1.0 and p >= 0.99.
BUILD_LR: Final = 5e-4


def action_segments(paths: list[Path]) -> dict[str, list[FloatArray]]:
    """Robot rows (T, 7) of each action occurrence kept for its ProMP (module docstring)."""
    out: dict[str, list[FloatArray]] = {}
    for demo in read_demos(paths):
        assert demo.path is not None
        recs = read_actions(demo.path)
        check_actions(demo, recs)
        for i, rec in enumerate(recs):
            if i + 1 < len(recs) and recs[i + 1].label == rec.label:
                continue  # a failed attempt, done again
            t0 = float(demo.human_t_s[rec.start_row])
            m = (demo.robot_t_s >= t0) & (demo.robot_t_s <= rec.t_end_s)
            if int(m.sum()) < 2:
                raise ConfigError(f"action {i} ({rec.label}) has no robot rows",
                                  source=str(demo.path))
            out.setdefault(rec.label, []).append(np.asarray(demo.robot_q[m]))
    return out


def build_task(
    name: str, out: str | Path, *, demos: int = 60, seed: int = 1,
    epochs: int = 150, lr: float = BUILD_LR, demos_dir: str | Path | None = None,
    progress: TextIO | None = None,
) -> dict[str, Any]:
    """Synthesise ``demos`` task demonstrations (kept in ``demos_dir`` when given), fit
    the ProMPs, train and export the haptic model, write the task into ``out``."""
    from hrc.train.haptic import (  # noqa: PLC0415 (torch: only when building)
        HapticConfig,
        export_haptic,
        load_haptic_data,
        train_haptic,
    )

    if name not in TASKS:
        raise ConfigError(f"unknown task {name!r} (known: {', '.join(TASKS)})")
    dest = Path(out)
    dest.mkdir(parents=True, exist_ok=True)
    tmp = None if demos_dir is not None else tempfile.mkdtemp(prefix="hrc-task-")
    where = Path(demos_dir if demos_dir is not None else tmp)  # type: ignore[arg-type]
    try:
        paths = synth_task_demos(where, demos, seed, TaskSynthOptions())
        grammar_file = dest / f"{name}.pcfg"
        grammar_file.write_text(HANDOVER_GRAMMAR, encoding="utf-8")
        grammar = load_grammar(str(grammar_file))
        segments = action_segments(paths)
        files: dict[str, str] = {}
        for a in grammar.classes:
            if a not in segments:
                raise ConfigError(f"no demonstrated {a!r} to fit its ProMP")
            fit_promp(segments[a]).save(dest / f"{a}.promp")
            files[a] = f"{a}.promp"
        data = load_haptic_data(paths, grammar.classes)
        cfg = HapticConfig(epochs=epochs, lr=lr, ae_lr=lr, seed=seed)
        trained = train_haptic(data, cfg, progress=progress)
        exp = export_haptic(trained, dest / "haptic.onnx")
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    start = synth_task_demo(0, seed).demo.robot_q[0]
    built = {
        "demos": demos,
        "seed": seed,
        "generator": "hrc.demos.synth_task",
        "promp_occurrences": {a: len(segments[a]) for a in grammar.classes},
        "haptic": asdict(trained.report),
        "haptic_config": asdict(trained.config),
        "onnx_parity_max_abs_diff": exp.max_abs_diff,
    }
    write_manifest(dest, name=name, grammar=grammar_file.name, actions=files,
                   haptic_model="haptic.onnx", start=start, built=built)
    return built

