"""hrc-robot subcommands: demonstrations and ProMPs (registered by hrc.cli.robot).

``synth-demos`` generates demonstrations, ``label`` labels one (by span,
interactively, or from the arm's motion onset), ``train-promp`` fits a
response ProMP on demonstrations, ``promp-sample`` writes its 250 Hz
trajectory as CSV, ``plot-promp`` draws it. docs/demonstrations.md, docs/promp.md.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any, TextIO

from hrc.cli.common import port
from hrc.errors import ConfigError
from hrc.taps.config import add_tap_arguments


def _csv_list(text: str) -> list[str]:
    return [p.strip() for p in text.split(",") if p.strip()]


def _floats(text: str) -> list[float]:
    try:
        return [float(v) for v in _csv_list(text)]
    except ValueError:
        raise argparse.ArgumentTypeError(f"need comma-separated numbers, got {text!r}") from None


def _range(text: str) -> tuple[float, float]:
    v = _floats(text)
    if len(v) != 2:
        raise argparse.ArgumentTypeError(f"need MIN,MAX, got {text!r}")
    return v[0], v[1]


def _cmd_synth(args: argparse.Namespace) -> int:
    from hrc.cli.progress import CountProgress  # noqa: PLC0415
    from hrc.demos.synth import SynthOptions, synth_demos  # noqa: PLC0415

    opts = SynthOptions(stand_s=args.stand_s) if args.stand_s else SynthOptions()
    paths = synth_demos(
        Path(args.out),
        _csv_list(args.gestures),
        args.per_gesture,
        args.seed,
        options=opts,
        label_truth=args.label_truth,
        on_demo=None if args.quiet else CountProgress("synth-demos"),
    )
    for p in paths:
        print(p)
    return 0


def _ask(prompt: str, default: str, stdin: TextIO, stdout: TextIO) -> str:
    stdout.write(f"{prompt} [{default}]: ")
    stdout.flush()
    line = stdin.readline()
    if not line:
        raise ConfigError(f"no answer for {prompt!r} (end of input)")
    return line.strip() or default


def ask_span(
    n_rows: int,
    gesture: str,
    start: int,
    end: int,
    *,
    stdin: TextIO,
    stdout: TextIO,
) -> tuple[str, int, int]:
    """Ask for the gesture and its first/last row, offering the given ones as defaults."""
    g = _ask("gesture", gesture, stdin, stdout)
    try:
        s = int(_ask(f"first row of the gesture (0..{n_rows - 1})", str(start), stdin, stdout))
        e = int(_ask(f"last row of the gesture ({s}..{n_rows - 1})", str(end), stdin, stdout))
    except ValueError as exc:
        raise ConfigError(f"a row number must be an integer ({exc})") from None
    return g, s, e


def _cmd_label(args: argparse.Namespace) -> int:
    from hrc.demos.format import read_demo, span_labels, write_labels  # noqa: PLC0415
    from hrc.demos.onset import suggest_span  # noqa: PLC0415

    demo = read_demo(args.demo)
    n = len(demo.human_t_s)
    gesture = args.gesture or demo.gesture
    modes = sum((args.interactive, args.suggest, args.start is not None or args.end is not None))
    if modes != 1:
        raise ConfigError("give exactly one of --start/--end, --interactive or --suggest")
    if args.suggest:
        s = suggest_span(demo)
        print(
            f"{args.demo}: {gesture} rows {s.start}..{s.end} "
            f"(t {demo.human_t_s[s.start]:.3f}..{demo.human_t_s[s.end]:.3f} s; from the {s.method},"
            f" arm moves {s.robot.t_start_s:.3f}..{s.robot.t_end_s:.3f} s)"
        )
        if not args.apply:
            return 0
        start, end = s.start, s.end
    elif args.interactive:
        from hrc.demos import plot  # noqa: PLC0415

        plt = plot.pyplot(interactive=True)
        try:
            sug = suggest_span(demo)
        except ConfigError:
            sug = None
        fig = plot.demo_figure(plt, demo, sug)
        if args.plot:
            plot.save(fig, args.plot)
        if plot.can_show(plt):
            plt.show(block=False)
            plt.pause(0.1)
        gesture, start, end = ask_span(
            n,
            gesture,
            sug.start if sug else 0,
            sug.end if sug else n - 1,
            stdin=sys.stdin,
            stdout=sys.stdout,
        )
        plt.close(fig)
    else:
        if args.start is None or args.end is None:
            raise ConfigError("--start and --end go together")
        start, end = args.start, args.end
    labels = span_labels(n, gesture, start, end)
    path = write_labels(Path(args.demo), labels)
    print(f"{path}: rows {start}..{end} {gesture}, {n - (end - start + 1)} stand")
    return 0


def _cmd_train_promp(args: argparse.Namespace) -> int:
    from hrc.demos.format import read_demos  # noqa: PLC0415
    from hrc.demos.training import train_promp  # noqa: PLC0415

    demos = read_demos(args.demos)
    if args.gesture:
        demos = [d for d in demos if d.gesture == args.gesture]
        if not demos:
            raise ConfigError(f"no demonstration of {args.gesture!r} among those given")
    model, segments = train_promp(demos, whole=args.whole, n_basis=args.n_basis)
    model.save(args.output)
    lengths = [len(s) for s in segments]
    print(
        f"{args.output}: {len(demos)} demonstrations of {demos[0].gesture}, "
        f"{min(lengths)}..{max(lengths)} rows, mean duration {model.duration_s:.3f} s"
    )
    return 0


def _cmd_promp_sample(args: argparse.Namespace) -> int:
    import numpy as np  # noqa: PLC0415

    from hrc.robot.promp import DT, load  # noqa: PLC0415

    model = load(args.model)
    if args.final_joints is not None:
        q = list(args.final_joints)
        if len(q) == model.dims - 1:  # joints only: the gripper keeps its learned end
            q.append(float(model.mean_trajectory(dt=DT)[-1, -1]))
        if len(q) != model.dims:
            raise ConfigError(f"--final-joints needs {model.dims - 1} or {model.dims} values")
        model = model.condition(np.asarray(q), sigma=args.sigma)
    std = model.std_trajectory(args.duration, DT)
    if args.sample:
        rng = np.random.default_rng(args.seed)
        trajs = [(i + 1, model.sample(rng, args.duration, DT)) for i in range(args.sample)]
    else:
        trajs = [(0, model.mean_trajectory(args.duration, DT))]
    names = [f"{n}_rad" if n.startswith("j") else f"{n}_pos" for n in model.names]
    header = ["sample_n", "t_s", *names, *(n.replace("_", "_std_", 1) for n in names)]
    lines = [",".join(header)]
    for k, traj in trajs:
        for i, (row, srow) in enumerate(zip(traj.tolist(), std.tolist(), strict=True)):
            cells = [str(k), repr(round(i * DT, 9)), *map(repr, row), *map(repr, srow)]
            lines.append(",".join(cells))
    try:
        Path(args.output).write_text("\n".join(lines) + "\n", encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot write ({exc})", source=args.output) from exc
    what = f"{args.sample} samples" if args.sample else "the mean"
    print(f"{args.output}: {what}, {len(std)} rows at 250 Hz")
    return 0


def _cmd_plot_promp(args: argparse.Namespace) -> int:
    from hrc.demos import plot  # noqa: PLC0415
    from hrc.robot.promp import load  # noqa: PLC0415

    plt = plot.pyplot(interactive=False)
    model = load(args.model)
    segments = []
    if args.demos:
        from hrc.demos.format import read_demos  # noqa: PLC0415
        from hrc.demos.training import response_segment  # noqa: PLC0415

        segments = [response_segment(d, whole=args.whole) for d in read_demos(args.demos)]
    fig = plot.promp_figure(plt, model, segments)
    print(plot.save(fig, args.output))
    plt.close(fig)
    return 0


def _cmd_record(args: argparse.Namespace) -> int:
    import asyncio  # noqa: PLC0415
    import signal  # noqa: PLC0415

    from hrc.demos.format import write_demo  # noqa: PLC0415
    from hrc.robot.config import RobotNetworkConfig, SimArmConfig, load_robot_config  # noqa: PLC0415
    from hrc.robot.promp import load  # noqa: PLC0415
    from hrc.robot.record import DemoRecorder, JointSource, ScriptedMotion  # noqa: PLC0415

    out = Path(args.out)
    if out.exists() and any(out.iterdir()):
        raise ConfigError("exists and is not empty: never overwritten", source=str(out))
    from hrc.taps import TapContext, open_taps  # noqa: PLC0415
    from hrc.taps.config import TapsConfig, apply_tap_arguments  # noqa: PLC0415

    if args.config:
        cfg = load_robot_config(args.config)
        net, arm_cfg, taps_cfg = cfg.network, cfg.arm, cfg.taps
    else:
        net, arm_cfg = RobotNetworkConfig(human_port=args.human_port), SimArmConfig()
        taps_cfg = TapsConfig()
    taps_cfg = apply_tap_arguments(taps_cfg, args)
    arm: Any = None
    if isinstance(arm_cfg, SimArmConfig):
        if not args.script:
            raise ConfigError("the sim arm needs --script RESPONSE.promp (the motion to record)")
        source: JointSource = ScriptedMotion(
            load(args.script).mean_trajectory(), delay_s=args.script_delay
        )
    else:
        from hrc.robot.arm.factory import arm_factory  # noqa: PLC0415

        arm = arm_factory(arm_cfg)()
        arm.connect_manual()  # moved by hand: manual (teach) mode, never servo mode
        source = arm

    async def main() -> None:
        meta = {"demo": {"gesture": args.gesture, "out": str(out)}}
        taps = open_taps(taps_cfg, TapContext(role="record", metadata=meta))
        rec = DemoRecorder(net, source, args.gesture, taps=taps)
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, rec.stop)
        if not args.seconds and sys.stdin.isatty():
            loop.add_reader(sys.stdin.fileno(), rec.stop)
            print("recording: press Enter (or Ctrl-C) to stop", file=sys.stderr)
        try:
            demo = await rec.run(args.seconds)
        finally:
            await asyncio.to_thread(taps.close)
        path = write_demo(out, demo)
        c = rec.receiver.counters
        print(
            f"{path}: {len(demo.human_t_s)} FRAMEs ({demo.meta.human_rate_hz:g} Hz, "
            f"{c['lost']} lost), {len(demo.robot_t_s)} joint samples "
            f"({demo.meta.robot_rate_hz:g} Hz)"
        )

    try:
        asyncio.run(main())
    finally:
        if arm is not None:
            arm.close()
    return 0


def _cmd_bench_promp(args: argparse.Namespace) -> int:
    from hrc.bench import promp  # noqa: PLC0415

    result = promp.run(args.demos, args.steps, mp_budget_mb=args.mp_budget_mb)
    print(promp.format_table(result))
    if args.json:
        Path(args.json).write_text(promp.to_json(result) + "\n", encoding="utf-8")
    return 0


def register(sub: Any, bench: Any) -> None:
    """Add this topic's subcommands to ``sub`` and ``bench promp`` to ``bench``."""
    bp = bench.add_parser("promp", help="ProMP fit: ours vs movement_primitives (bench extra)")
    bp.add_argument("--demos", type=int, default=20)
    bp.add_argument("--steps", type=int, default=3000)
    bp.add_argument("--mp-budget-mb", type=float, default=600.0, help="movement_primitives memory")
    bp.add_argument("--json", help="write the results as JSON here")
    bp.set_defaults(func=_cmd_bench_promp)
    s = sub.add_parser("synth-demos", help="generate realistic demonstrations (no hardware)")
    s.add_argument("--out", required=True, help="folder to write <gesture>_<NNN>/ into")
    s.add_argument("--gestures", default="wave,grab", help="comma-separated: wave, grab")
    s.add_argument("--per-gesture", type=int, default=20)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--stand-s", type=_range, help="MIN,MAX seconds of each stand (2,4)")
    s.add_argument(
        "--label-truth",
        action="store_true",
        help="also write the true labels.csv (TEST ONLY: a recording has no labels)",
    )
    s.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    s.set_defaults(func=_cmd_synth)

    lab = sub.add_parser("label", help="write labels.csv: the gesture's rows, stand elsewhere")
    lab.add_argument("demo", help="demonstration folder")
    lab.add_argument("--gesture", help="the gesture (default: meta.json's)")
    lab.add_argument("--start", type=int, help="first row of the gesture (0-based data row)")
    lab.add_argument("--end", type=int, help="last row of the gesture (inclusive)")
    lab.add_argument("--interactive", action="store_true", help="plot, then ask for the span")
    lab.add_argument("--plot", help="with --interactive: also save the figure here")
    lab.add_argument("--suggest", action="store_true", help="propose the span from the arm")
    lab.add_argument("--apply", action="store_true", help="with --suggest: write it")
    lab.set_defaults(func=_cmd_label)

    r = sub.add_parser("record", help="record one demonstration (human FRAMEs + arm joints)")
    r.add_argument("--gesture", required=True, help="what the person demonstrates")
    r.add_argument("--out", required=True, help="the demonstration folder to create")
    r.add_argument("--config", help="robot.toml: [network] and [arm] (default: sim, local)")
    r.add_argument("--human-port", type=port, default=47700, help="without --config")
    r.add_argument("--seconds", type=float, help="stop after this long (default: Enter)")
    r.add_argument("--script", help="sim arm: the response ProMP whose mean it follows")
    r.add_argument("--script-delay", type=float, default=1.0, help="sim arm: s before moving")
    add_tap_arguments(r)
    r.set_defaults(func=_cmd_record)

    t = sub.add_parser("train-promp", help="fit a response ProMP on demonstrations' robot.csv")
    t.add_argument("demos", nargs="+", help="demo folders or folders of them")
    t.add_argument("-o", "--output", required=True, help="the .promp (npz) file to write")
    t.add_argument("--gesture", help="only demonstrations of this gesture")
    t.add_argument("--whole", action="store_true", help="whole robot.csv, not onset..rest")
    t.add_argument("--n-basis", type=int, default=15)
    t.set_defaults(func=_cmd_train_promp)

    p = sub.add_parser("promp-sample", help="a ProMP's 250 Hz trajectory (mean or samples) as CSV")
    p.add_argument("model", help="a .promp file")
    p.add_argument("-o", "--output", required=True, help="CSV to write")
    p.add_argument("--duration", type=float, help="seconds (default: the demos' mean)")
    p.add_argument("--final-joints", type=_floats, help="condition the end on j1..j6[,gripper]")
    p.add_argument("--sigma", type=float, default=1e-4, help="conditioning variance")
    p.add_argument("--sample", type=int, default=0, help="N draws instead of the mean")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=_cmd_promp_sample)

    f = sub.add_parser("plot-promp", help="draw a ProMP (mean +- 2 std) to a PNG (matplotlib)")
    f.add_argument("model", help="a .promp file")
    f.add_argument("-o", "--output", required=True, help="image file (png, pdf, svg)")
    f.add_argument("--demos", nargs="*", help="overlay these demonstrations' responses")
    f.add_argument("--whole", action="store_true", help="overlay whole robot.csv files")
    f.set_defaults(func=_cmd_plot_promp)
