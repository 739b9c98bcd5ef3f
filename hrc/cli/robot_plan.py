"""hrc-robot subcommands: build-task, plan (registered by hrc.cli.robot). docs/planner.md.

torch is imported only by build-task (through hrc.train.haptic).
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from hrc.cli.common import print_json


def _cmd_build(args: argparse.Namespace) -> int:
    from hrc.plan.build import build_task  # noqa: PLC0415

    built = build_task(
        args.task, args.out, demos=args.demos, seed=args.seed, epochs=args.epochs,
        lr=args.lr, demos_dir=args.keep_demos, progress=None if args.quiet else sys.stderr,
    )
    h = built["haptic"]
    val = "n/a" if h["val_accuracy"] is None else f"{h['val_accuracy']:.3f}"
    print(f"{args.task}: {args.demos} demos, ProMPs {built['promp_occurrences']}, haptic model "
          f"train accuracy {h['train_accuracy']:.3f}, held-out {val} ({h['seconds']:.1f} s), "
          f"ONNX parity {built['onnx_parity_max_abs_diff']:.2g} -> {args.out}")
    return 0


def _fmt_step(s: Any) -> str:
    what = s.action if s.action is not None else "END"
    head = (f"{s.index + 1:>2}. {what:<8} grammar {s.grammar_prob:.3f}  model {s.model_prob:.3f}"
            f"  score {s.score:.3f}  ({s.reason}; {s.model})")
    alts = [f"{c.action or 'END'} {c.score:.3f} [{c.why}]" for c in s.alternatives]
    return head + ("\n      rejected: " + ", ".join(alts) if alts else "")


def _cmd_plan(args: argparse.Namespace) -> int:
    from hrc.plan.planner import Planner  # noqa: PLC0415
    from hrc.plan.runner import run_closed_loop, sentence_trajectory  # noqa: PLC0415
    from hrc.plan.sim_world import GraspWorldArm  # noqa: PLC0415
    from hrc.plan.task import load_task  # noqa: PLC0415

    task = load_task(args.task)
    model, name = task.action_model(uniform=args.uniform)
    planner = Planner(task.grammar, model, max_steps=args.max_steps,
                      max_repeats=args.max_repeats, model_name=name)
    arm = GraspWorldArm(task.start, misses=args.misses)
    arm.connect()
    run = run_closed_loop(task, planner, arm)
    traj, starts = sentence_trajectory(task, run.sentence)
    if args.json:
        print_json({
            "task": task.name,
            "model": name,
            "misses": args.misses,
            "sentence": list(run.sentence),
            "complete": run.complete,
            "holding_at_end": arm.holding,
            "rows": run.rows,
            "duration_s": round(run.rows * 0.004, 3),
            "open_loop_rows": len(traj),
            "action_start_rows": list(starts),
            "steps": [s.to_json() for s in run.steps],
        })
    else:
        print(f"task {task.name} ({name} model, {args.misses} missed grasps in the sim world)")
        for s in run.steps:
            print(_fmt_step(s))
        print(f"sentence: {' '.join(run.sentence)}  complete: {run.complete}  "
              f"{run.rows} rows at 250 Hz ({run.rows * 0.004:.2f} s)")
    return 0 if run.complete else 1


def register(sub: Any, bench: Any) -> None:
    """Add build-task and plan to ``sub`` (no benchmark)."""
    b = sub.add_parser("build-task", help="build a planner task from synthetic demonstrations")
    b.add_argument("task", choices=("handover",))
    b.add_argument("--out", required=True, help="task folder to write (e.g. hrc/tasks/handover)")
    b.add_argument("--demos", type=int, default=60, help="synthetic demonstrations")
    b.add_argument("--seed", type=int, default=1)
    b.add_argument("--epochs", type=int, default=150, help="epochs of each training step")
    b.add_argument("--lr", type=float, default=5e-4, help="learning rate of both steps")
    b.add_argument("--keep-demos", help="write the demonstrations here (default: a temp folder)")
    b.add_argument("--quiet", action="store_true", help="no training progress on stderr")
    b.set_defaults(func=_cmd_build)
    p = sub.add_parser("plan", help="plan and run a task on the sim arm; print why each action")
    p.add_argument("--task", required=True, help="task folder (with task.json)")
    p.add_argument("--uniform", action="store_true",
                   help="ignore the haptic model: the grammar alone")
    p.add_argument("--json", action="store_true", help="one JSON object with every step")
    p.add_argument("--misses", type=int, default=0,
                   help="the sim world's first N grasps miss the object")
    p.add_argument("--max-steps", type=int, default=32)
    p.add_argument("--max-repeats", type=int, default=3,
                   help="identical actions in a row before the guard forbids another")
    p.set_defaults(func=_cmd_plan)

