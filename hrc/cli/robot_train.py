"""hrc-robot subcommands: train-intent, eval-intent (registered by hrc.cli.robot).

Everything heavy is imported inside the commands: torch only for train-intent,
and hrc.demos only when demonstrations are read.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from hrc.cli.common import print_json
from hrc.errors import ConfigError

#: The daemon's default staleness bound (network.stale_ms): a longer gap resets the state.
DEFAULT_MAX_GAP_MS = 100.0


def _ints(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated integers, got {text!r}"
        ) from None


def _floats(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated numbers, got {text!r}"
        ) from None


def _cmd_train(args: argparse.Namespace) -> int:
    from hrc.learn.demo_sequences import load_sequences  # noqa: PLC0415
    from hrc.learn.sequences import classes_from_labels, encode_labels  # noqa: PLC0415
    from hrc.robot.intent.model_spec import max_pressure_of  # noqa: PLC0415
    from hrc.train.determinism import reproducibility_note  # noqa: PLC0415
    from hrc.train.export import export_intent  # noqa: PLC0415
    from hrc.train.intent import TrainConfig, train_intent  # noqa: PLC0415
    from hrc.train.progress import ProgressBar  # noqa: PLC0415

    overrides: dict[str, Any] = {
        k: v
        for k, v in {
            "sizes": args.sizes,
            "dropouts": args.dropouts,
            "lr": args.lr,
            "epochs": args.epochs,
            "patience": args.patience,
            "batch_size": args.batch_size,
            "tbptt_steps": args.tbptt,
            "seed": args.seed,
            "val_fraction": args.val_fraction,
            "threads": args.threads,
            "threshold": args.threshold,
            "lr_decay": args.lr_decay,
            "lr_patience": args.lr_patience,
        }.items()
        if v is not None
    }
    if args.small:
        cfg = TrainConfig.small(**overrides)
    else:
        if "sizes" in overrides and "dropouts" not in overrides:
            overrides["dropouts"] = None  # the thesis' 0.2 then 0.3 for the new depth
        cfg = TrainConfig(**overrides)
    note = reproducibility_note(cfg.threads)
    if note is not None:
        print(f"note: {note}", file=sys.stderr)
    seqs, groups = load_sequences(args.demos, args.max_gap_ms / 1e3)
    classes = classes_from_labels(s.labels for s in seqs)
    data = [(s.features, encode_labels(s.labels, classes, source=s.name)) for s in seqs]
    progress = None if args.quiet else ProgressBar(cfg.epochs, sys.stderr)
    trained = train_intent(data, classes, groups, cfg, progress=progress)
    held = [seqs[i].features for i in trained.val_indices] or [s.features for s in seqs]
    report = export_intent(
        trained, args.output, held_out=held, max_pressure=max_pressure_of(s.features for s in seqs)
    )
    h = trained.history
    best = next(e for e in h.epochs if e.epoch == h.best_epoch)
    print_json(
        {
            "model": str(report.path),
            "history": str(report.history_path),
            "classes": list(classes),
            "layers": list(cfg.sizes),
            "params_keras": h.n_params_keras,
            "params_torch": h.n_params_torch,
            "sequences": len(seqs),
            "train_demos": len(h.train_groups),
            "val_demos": len(h.val_groups),
            "epochs": len(h.epochs),
            "best_epoch": h.best_epoch,
            "train_loss": best.train_loss,
            "val_loss": best.val_loss,
            "val_accuracy": best.val_accuracy,
            "parity_max_abs_diff": report.max_abs_diff,
            "parity_steps": report.n_steps,
            "parity_on": "validation demos" if trained.val_indices else "training demos",
        }
    )
    return 0


def _cmd_eval(args: argparse.Namespace) -> int:
    from hrc.learn.demo_sequences import load_sequences  # noqa: PLC0415
    from hrc.learn.evaluate import evaluate, write_report  # noqa: PLC0415
    from hrc.learn.report import report_dict  # noqa: PLC0415
    from hrc.robot.intent.decision import DecisionConfig  # noqa: PLC0415
    from hrc.robot.intent.onnx_model import IntentModel  # noqa: PLC0415

    spec = IntentModel.load(args.model).spec
    cfg = DecisionConfig(
        threshold=args.threshold if args.threshold is not None else spec.threshold,
        min_time_s=args.min_time_s,
        refractory_s=args.refractory_s,
        classes=spec.classes,
        max_gap_s=args.max_gap_ms / 1e3,
    )
    # Whole demonstrations: evaluate() applies the daemon's gap rule itself.
    seqs, _ = load_sequences(args.demos, float("inf"))
    if args.decoder == "both":
        return _eval_both(args, seqs, cfg)
    report = evaluate(args.model, seqs, cfg, decoder=args.decoder, gep=_gep_config(args, cfg))
    files = write_report(report, args.out)
    d = report_dict(report)
    print_json(
        {
            "report": [str(f) for f in files],
            "frame_accuracy": d["frame_accuracy"],
            "gestures": len(report.gestures),
            "detected": sum(e.detected for e in report.gestures),
            "false_triggers": d["false_triggers"],
            "false_triggers_per_min": d["false_triggers_per_min"],
            "median_latency_s": d["median_latency_s"],
            "goals_passed": all(g.passed for g in report.goals),
        }
    )
    if args.check and not all(g.passed for g in report.goals):
        failed = ", ".join(g.name for g in report.goals if not g.passed)
        raise ConfigError(f"goals not met: {failed} (see {files[0]})")
    return 0


def _gep_config(args: argparse.Namespace, cfg: Any) -> Any:
    from hrc.robot.intent.gep_decoder import GepConfig  # noqa: PLC0415

    return GepConfig(commit_prob=args.commit_prob, classes=cfg.classes, grammar=args.grammar or "")


def _eval_both(args: argparse.Namespace, seqs: Any, cfg: Any) -> int:
    """Threshold policy and GEP decoder on the same demonstrations, side by side."""
    from hrc.learn.evaluate import evaluate  # noqa: PLC0415
    from hrc.learn.report import comparison_rows, write_comparison  # noqa: PLC0415

    reports = {
        kind: evaluate(args.model, seqs, cfg, decoder=kind, gep=_gep_config(args, cfg))
        for kind in ("threshold", "gep")
    }
    files = write_comparison(reports, args.out)
    print_json({"report": [str(f) for f in files], "decoders": comparison_rows(reports)})
    if args.check and not all(g.passed for r in reports.values() for g in r.goals):
        raise ConfigError(f"goals not met by every decoder (see {files[0]})")
    return 0


def _cmd_build_models(args: argparse.Namespace) -> int:
    from hrc.train.bundle import BundleRecipe, build_bundle, summary_lines  # noqa: PLC0415

    recipe = BundleRecipe(
        per_gesture=args.per_gesture,
        heldout_per_gesture=args.heldout,
        train_seed=args.seed,
        heldout_seed=args.seed + 1,
        small=args.small,
        epochs=args.epochs,
        threshold=args.threshold,
    )
    report = build_bundle(
        args.out, recipe, work=args.work, progress=None if args.quiet else sys.stderr
    )
    for line in summary_lines(report):
        print(line)
    if args.check and not report.goals_passed:
        raise ConfigError("the bundle misses its evaluation goals (see manifest.json)")
    return 0


def register(sub: Any, bench: Any) -> None:
    """Add this topic's subcommands to ``sub`` (no benchmarks)."""
    del bench
    t = sub.add_parser(
        "train-intent",
        help="train the intent LSTM on labelled demonstrations and export the ONNX step model",
    )
    t.add_argument("demos", nargs="+", help="demonstration folders, or folders of them")
    t.add_argument("-o", "--output", required=True, help="model file to write (.onnx)")
    t.add_argument("--small", action="store_true", help="a small fast model (tests, CI)")
    t.add_argument("--sizes", type=_ints, help="LSTM sizes, e.g. 32,16 (default: thesis)")
    t.add_argument("--dropouts", type=_floats, help="input dropout per layer, e.g. 0.2,0.3")
    t.add_argument("--epochs", type=int)
    t.add_argument("--patience", type=int, help="epochs without a better validation loss")
    t.add_argument("--lr", type=float, help="Adam learning rate")
    t.add_argument(
        "--lr-decay",
        type=float,
        help="learning-rate factor on a plateau (1: off; default 1, with --small 0.5)",
    )
    t.add_argument("--lr-patience", type=int, help="epochs without improvement before a decay")
    t.add_argument("--batch-size", type=int, help="sequences per update")
    t.add_argument("--tbptt", type=int, help="truncated-BPTT window in frames (0: whole)")
    t.add_argument("--seed", type=int)
    t.add_argument("--val-fraction", type=float, help="share of demonstrations held out")
    t.add_argument(
        "--threads",
        type=int,
        help="torch threads (default 1, bit-reproducible; other counts repeat only for themselves)",
    )
    t.add_argument("--threshold", type=float, help="default trigger threshold stored in the model")
    t.add_argument(
        "--max-gap-ms",
        type=float,
        default=DEFAULT_MAX_GAP_MS,
        help="cut demonstrations where the glove time jumps by more (the daemon's stale_ms)",
    )
    t.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    t.set_defaults(func=_cmd_train)

    m = sub.add_parser(
        "build-models", help="rebuild the bundled models from synthetic demonstrations"
    )
    m.add_argument("--out", required=True, help="folder (the package's: hrc/models)")
    m.add_argument("--work", help="demonstrations and the eval report (default OUT/build)")
    m.add_argument("--per-gesture", type=int, default=20, help="training demos per gesture")
    m.add_argument("--heldout", type=int, default=5, help="held-out demos per gesture")
    m.add_argument("--seed", type=int, default=0, help="training seed (held-out: seed + 1)")
    m.add_argument("--small", action="store_true", help="a small model (CI's check)")
    m.add_argument("--epochs", type=int, help="override the training epochs")
    m.add_argument("--threshold", type=float, default=0.75, help="trigger threshold stored")
    m.add_argument("--check", action="store_true", help="exit 2 unless the goals are met")
    m.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    m.set_defaults(func=_cmd_build_models)

    e = sub.add_parser(
        "eval-intent", help="evaluate an intent model on labelled demonstrations (report)"
    )
    e.add_argument("model", help="intent model (.onnx)")
    e.add_argument("demos", nargs="+", help="demonstration folders, or folders of them")
    e.add_argument("--out", required=True, help="report folder (report.md, report.json, PNGs)")
    e.add_argument("--threshold", type=float, help="default: the model's")
    e.add_argument("--min-time-s", type=float, default=0.06)
    e.add_argument("--refractory-s", type=float, default=1.0)
    e.add_argument("--max-gap-ms", type=float, default=DEFAULT_MAX_GAP_MS)
    e.add_argument(
        "--decoder",
        choices=("threshold", "gep", "both"),
        default="threshold",
        help="the daemon's [intent] decoder; both: side-by-side comparison.md",
    )
    e.add_argument("--grammar", help="gep: task grammar (.pcfg; default: bundled gestures)")
    e.add_argument("--commit-prob", type=float, default=0.8, help="gep: commit probability")
    e.add_argument("--check", action="store_true", help="exit 2 unless every goal is met")
    e.set_defaults(func=_cmd_eval)
