"""``hrc-robot fuzz``, ``hrc-robot soak`` and ``hrc-robot bench load``: reliability
runs (docs/reliability.md). Benchmark-style: long, and not part of the tests."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any


def _write(path: str | None, text: str) -> None:
    if path:
        Path(path).write_text(text + "\n", encoding="utf-8")


def _cmd_fuzz(args: argparse.Namespace) -> int:
    from hrc.bench import fuzz  # noqa: PLC0415

    crash_dir = Path(args.crashes) if args.crashes else None
    reports = fuzz.run(args.minutes, names=args.target, seed=args.seed, crash_dir=crash_dir)
    print(fuzz.format_table(reports))
    _write(args.json, fuzz.to_json(reports))
    crashes = sum(len(r.crashes) for r in reports.values())
    for name, r in reports.items():
        for c in r.crashes[:3]:
            print(f"CRASH {name}: {c['error']} ({c.get('file', 'input ' + c['input_hex'][:64])})")
    return 1 if crashes else 0


def _cmd_soak(args: argparse.Namespace) -> int:
    from hrc.bench import soak  # noqa: PLC0415

    result = soak.run(args.minutes, sample_s=args.sample_s, seed=args.seed)
    print(soak.format_table(result))
    _write(args.json, soak.to_json(result))
    return 0 if result.ok else 1


def _cmd_bench_load(args: argparse.Namespace) -> int:
    from hrc.bench import load  # noqa: PLC0415

    result = load.run(streams=args.streams, rate_hz=args.rate_hz, seconds=args.seconds)
    print(load.format_table(result))
    _write(args.json, load.to_json(result))
    return 0


def register(sub: Any, bench: Any) -> None:
    """Add this topic's subcommands to ``sub`` and its benchmarks to ``bench``."""
    f = sub.add_parser("fuzz", help="mutational fuzzing of every parser of outside input")
    f.add_argument("--minutes", type=float, default=1.0, help="total, shared by the targets")
    f.add_argument("--target", action="append", help="only this target (repeatable)")
    f.add_argument("--seed", type=int, default=0)
    f.add_argument("--crashes", help="save crashing inputs in this folder")
    f.add_argument("--json", help="write the results as JSON here")
    f.set_defaults(func=_cmd_fuzz)
    s = sub.add_parser("soak", help="the full demo loop for N minutes: memory, fds, counters")
    s.add_argument("--minutes", type=float, default=30.0)
    s.add_argument("--sample-s", type=float, default=10.0, help="seconds between samples")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--json", help="write the results as JSON here")
    s.set_defaults(func=_cmd_soak)
    b = bench.add_parser("load", help="one robot daemon fed by many 1 kHz human streams")
    b.add_argument("--streams", type=int, default=10)
    b.add_argument("--rate-hz", type=float, default=1000.0, help="per stream")
    b.add_argument("--seconds", type=float, default=10.0)
    b.add_argument("--json", help="write the results as JSON here")
    b.set_defaults(func=_cmd_bench_load)
