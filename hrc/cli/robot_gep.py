"""hrc-robot subcommands: gep-parse and bench gep (registered by hrc.cli.robot).

``gep-parse`` runs the Generalized Earley Parser on a probability matrix (.npy
or .json, T x C) and prints JSON: offline one object (best sentence, log
probability, frame labels), ``--online`` one line per frame. docs/gep.md.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from hrc.cli.common import print_json
from hrc.errors import ConfigError


def _names(text: str) -> list[str]:
    return [p.strip() for p in text.split(",") if p.strip()]


def load_probs(path: str) -> npt.NDArray[np.float64]:
    """A T x C matrix from .npy, or .json (a list of rows, or an object with
    ``classifier_output_frames_by_classes`` as in the GEP oracle files)."""
    p = Path(path)
    try:
        if p.suffix == ".npy":
            data: Any = np.load(p, allow_pickle=False)
        else:
            data = json.loads(p.read_text(encoding="utf-8"))
            if isinstance(data, dict):
                data = data.get("input", data).get("classifier_output_frames_by_classes")
    except (OSError, ValueError) as e:
        raise ConfigError(f"cannot read probabilities: {e}", source=path) from None
    try:
        a = np.asarray(data, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError("probabilities must be a T x C matrix of numbers", source=path) from None
    if a.ndim != 2:
        raise ConfigError(f"probabilities must be a T x C matrix, got shape {a.shape}", source=path)
    return a


def _log(v: float) -> float | None:
    return v if math.isfinite(v) else None  # JSON has no -Infinity: null means log 0


def _cmd_parse(args: argparse.Namespace) -> int:
    from hrc.gep import OnlineParser, load_grammar, parse  # noqa: PLC0415

    grammar = load_grammar(args.grammar, classes=_names(args.classes) if args.classes else None)
    probs = load_probs(args.probs)
    if args.online:
        online = OnlineParser(grammar, prior=args.prior, complete_only=False)
        for row in probs:
            s = online.push(row)
            print_json({
                "t": s.t,
                "prefix": list(s.prefix),
                "log_prob": _log(s.log_prob),
                "log_prefix_prob": _log(s.log_prefix_prob),
                "segment": s.segment,
                "segment_prob": s.segment_prob,
                "next": s.next_symbol(grammar.classes),
                "end_prob": s.end_prob,
                "exact": s.exact,
            })
        return 0
    r = parse(grammar, probs, prior=args.prior, complete_only=not args.any_prefix)
    print_json({
        "sentence": list(r.sentence),
        "classes": list(r.classes),
        "log_prob": _log(r.log_prob),
        "labels": [grammar.classes[k] for k in r.labels],
        "label_classes": list(r.labels),
        "segment_ends": list(r.segment_ends),
        "exact": r.exact,
        "nodes": r.nodes,
    })
    return 0 if r.classes else 1


def _cmd_bench(args: argparse.Namespace) -> int:
    from hrc.bench import gep  # noqa: PLC0415

    report = gep.run(tuple(args.frames), baseline_frames=args.baseline_frames,
                     max_nodes=args.max_nodes, seed=args.seed)
    print(gep.format_table(report))
    if args.json:
        Path(args.json).write_text(gep.to_json(report) + "\n", encoding="utf-8")
    return 0


def register(sub: Any, bench: Any) -> None:
    """Add gep-parse to ``sub`` and gep to the ``bench`` subcommands."""
    p = sub.add_parser("gep-parse", help="parse class probabilities with a task grammar (GEP)")
    p.add_argument("--grammar", required=True, help="PCFG file (NLTK PCFG.fromstring syntax)")
    p.add_argument("--probs", required=True, help="T x C probabilities (.npy or .json)")
    p.add_argument("--prior", action="store_true", help="weigh by the grammar prior p(k | l, G)")
    p.add_argument("--online", action="store_true",
                   help="one JSON line per frame (best prefix, next-symbol distribution)")
    p.add_argument("--any-prefix", action="store_true",
                   help="offline: let any prefix end, as the reference parsers do")
    p.add_argument("--classes", help="class names in column order, e.g. stand,wave,grab")
    p.set_defaults(func=_cmd_parse)
    b = bench.add_parser("gep", help="GEP per-frame cost: online vs re-parse from scratch")
    b.add_argument("--frames", type=int, nargs="+", default=[100, 1000, 10000])
    b.add_argument("--baseline-frames", type=int, default=20,
                   help="frames at the end of each stream the from-scratch parse is timed on")
    b.add_argument("--max-nodes", type=int, default=2048)
    b.add_argument("--seed", type=int, default=0)
    b.add_argument("--json", help="write the results as JSON here")
    b.set_defaults(func=_cmd_bench)
