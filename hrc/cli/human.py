"""``hrc-human``: the human-side daemon and its tools."""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from hrc.cli import human_ops, human_security
from hrc.cli.common import base_parser, port, print_json, run_main, warn_truncated
from hrc.errors import CaptureError, NothingFoundError
from hrc.taps.config import add_tap_arguments, apply_tap_arguments


def _session_capture(text: str) -> str:
    from hrc.errors import ConfigError  # noqa: PLC0415
    from hrc.human.session_capture import check_capture_path  # noqa: PLC0415

    try:
        return check_capture_path(text)
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _cmd_decode_glove(args: argparse.Namespace) -> int:
    from hrc.glove.decode import decode_glove_file  # noqa: PLC0415 - keep start-up light
    from hrc.glove.framer import GloveFramer  # noqa: PLC0415

    framer = GloveFramer(silence_s=args.silence_ms / 1e3)
    raw = True if args.raw else None
    cut: list[str] = []
    frames = 0
    try:
        for d in decode_glove_file(args.capture, framer, raw=raw, warn=cut.append):
            frames += 1
            print_json({"t": d.t, "pressure": list(d.frame.pressures)})
    except CaptureError as exc:
        if exc.reason == "no_glove_records":  # read fine, holds nothing to decode: exit 1
            raise NothingFoundError(str(exc.detail)) from None
        raise
    finally:
        if args.stats:
            print(framer.counters.as_dict(), file=sys.stderr)
        for w in cut:
            warn_truncated("hrc-human", args.capture, w, f"{frames} glove frames")
    if not frames:  # an empty file, or bytes that never frame: say so, exit 1
        raise NothingFoundError(f"no glove frames in {args.capture}")
    return 0


def _cmd_sim_glove(args: argparse.Namespace) -> int:
    from hrc.glove.config import GloveEmulatorConfig  # noqa: PLC0415
    from hrc.glove.emulator import serve  # noqa: PLC0415

    cfg = GloveEmulatorConfig(
        period_s=args.period_ms / 1e3,
        script=args.script,
        capture=args.capture,
        loop=not args.once,
        byte_loss=args.loss,
        bit_flip=args.flip,
        stall_rate_hz=args.stall_rate,
        seed=args.seed,
        link_path=args.link,
        wait_for_start=not args.no_wait,
    )
    asyncio.run(serve(cfg))
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from hrc.bench import framing  # noqa: PLC0415

    rows = framing.run(
        seconds=args.seconds, seed=args.seed, captures=[Path(c) for c in args.capture]
    )
    print(framing.format_table(rows))
    if args.json:
        Path(args.json).write_text(
            framing.to_json(rows, seconds=args.seconds, seed=args.seed) + "\n", encoding="utf-8"
        )
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    from hrc.human.config import CaptureConfig, HumanConfig  # noqa: PLC0415
    from hrc.human.daemon import HumanDaemon  # noqa: PLC0415
    from hrc.ops.problems import refuse  # noqa: PLC0415
    from hrc.ops.validate_human import check_human_file  # noqa: PLC0415

    def overrides(config: HumanConfig) -> HumanConfig:
        config = dataclasses.replace(config, taps=apply_tap_arguments(config.taps, args))
        if args.dashboard:
            from hrc.dashboard.config import enable_at  # noqa: PLC0415

            dash = enable_at(config.dashboard, args.dashboard)
            config = dataclasses.replace(config, dashboard=dash)
        if args.capture:  # checked like [capture] path: its folder must be writable
            capture = CaptureConfig(path=os.path.abspath(args.capture))
            config = dataclasses.replace(config, capture=capture)
        return config

    # check-config's validation, all of it, before anything starts (one line per problem).
    config, problems = check_human_file(args.config, overrides)
    if problems or config is None:
        refuse(problems, args.config, "refusing to start")
    daemon = HumanDaemon(config, capture_path=args.capture)
    asyncio.run(daemon.run())
    return 0


def _cmd_check_config(args: argparse.Namespace) -> int:
    from hrc.human.config import describe  # noqa: PLC0415
    from hrc.ops.problems import refuse  # noqa: PLC0415
    from hrc.ops.validate_human import check_human_file  # noqa: PLC0415

    config, problems = check_human_file(args.config)
    if problems or config is None:
        refuse(problems, args.config, "check-config")
    print(describe(config))
    return 0


def _cmd_status(args: argparse.Namespace) -> int:
    from hrc.cli.status_output import show_status  # noqa: PLC0415
    from hrc.human.status_client import query_status_answer  # noqa: PLC0415
    from hrc.security import client_trailer, key_file_trailer  # noqa: PLC0415
    from hrc.wire import CRC32  # noqa: PLC0415

    host, port = args.host, args.port
    trailer = key_file_trailer(args.key) if args.key else CRC32
    if args.config:
        from hrc.human.config import load_human_config  # noqa: PLC0415
        from hrc.human.status_client import status_address  # noqa: PLC0415

        cfg = load_human_config(args.config)
        host, port = status_address(cfg.network)
        if not args.key:
            trailer = client_trailer(cfg.security)  # the daemon's key: it drops CRC requests
    got = asyncio.run(query_status_answer(host, port, timeout_s=args.timeout, trailer=trailer))
    return show_status(got, as_json=args.json, host=host, port=port)


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from hrc.human.calibrate import calibrate  # noqa: PLC0415
    from hrc.human.config import load_human_config  # noqa: PLC0415

    config = load_human_config(args.config)
    table = asyncio.run(calibrate(args.config, config, seconds=args.seconds))
    print(f"table frame written to {args.config}:")
    print(table.to_toml())
    return 0


def _cmd_bench_daemon(args: argparse.Namespace) -> int:
    from hrc.bench import daemon  # noqa: PLC0415

    rows = daemon.run(seconds=args.seconds)
    print(daemon.format_table(rows))
    if args.json:
        Path(args.json).write_text(daemon.to_json(rows) + "\n", encoding="utf-8")
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from hrc.demo_human import run_demo  # noqa: PLC0415

    return asyncio.run(run_demo(seconds=args.seconds, every=args.every, seed=args.seed))


def build_parser() -> argparse.ArgumentParser:
    p = base_parser("hrc-human", "Human-side daemon: glove and motion capture -> FRAME datagrams.")
    sub = p.add_subparsers(dest="command", required=True)

    d = sub.add_parser("decode-glove", help="decode a glove capture or raw dump to JSON lines")
    d.add_argument("capture", help="pcap/pcapng (link type 147) or a raw byte dump")
    d.add_argument("--raw", action="store_true", help="treat the file as a raw byte dump")
    d.add_argument("--silence-ms", type=float, default=4.0, help="inter-burst silence (default 4)")
    d.add_argument("--stats", action="store_true", help="print framer counters to stderr")
    d.set_defaults(func=_cmd_decode_glove)

    s = sub.add_parser("sim-glove", help="a glove emulator on a pty (prints its path)")
    s.add_argument("--period-ms", type=float, default=11.5)
    s.add_argument("--script", help="pressure script file (see hrc.glove.script)")
    s.add_argument("--capture", help="replay a recorded glove capture instead")
    s.add_argument("--once", action="store_true", help="stop at the end instead of looping")
    s.add_argument("--loss", type=float, default=0.0, help="per-byte loss probability")
    s.add_argument("--flip", type=float, default=0.0, help="per-byte bit-flip probability")
    s.add_argument("--stall-rate", type=float, default=0.0, help="stalls per second")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--link", help="keep a symlink to the pty here (like /dev/hrc-glove)")
    s.add_argument("--no-wait", action="store_true", help="stream without waiting for '1'")
    s.set_defaults(func=_cmd_sim_glove)

    b = sub.add_parser("bench", help="benchmarks (measured against a baseline in the same run)")
    bsub = b.add_subparsers(dest="bench", required=True)
    bf = bsub.add_parser("framing", help="glove framer vs the thesis' rfind(255)")
    bf.add_argument("--seconds", type=float, default=120.0, help="simulated glove time per dataset")
    bf.add_argument("--seed", type=int, default=1)
    bf.add_argument("--capture", action="append", default=[], help="capture with NAME.truth.json")
    bf.add_argument("--json", help="write the results as JSON here")
    bf.set_defaults(func=_cmd_bench)

    r = sub.add_parser("run", help="run the human-side daemon")
    r.add_argument("--config", required=True, help="daemon configuration (daemons/human.toml)")
    r.add_argument(
        "--capture",
        type=_session_capture,
        help="record glove reads, mocap frames and datagrams to this .pcapng",
    )
    r.add_argument(
        "--dashboard", metavar="ADDR", help="serve the dashboard at HOST:PORT ([dashboard] bind)"
    )
    add_tap_arguments(r)
    r.set_defaults(func=_cmd_run)

    cc = sub.add_parser(
        "check-config",
        help="run's start-up checks: every problem (exit 78), else the effective config",
    )
    cc.add_argument("--config", required=True)
    cc.set_defaults(func=_cmd_check_config)

    ca = sub.add_parser("calibrate", help="measure the table frame and write it into the config")
    ca.add_argument("--config", required=True, help="the daemon configuration to update")
    ca.add_argument("--seconds", type=float, default=1.0, help="average the markers this long")
    ca.set_defaults(func=_cmd_calibrate)

    st = sub.add_parser("status", help="ask a running daemon for its counters (CONTROL status)")
    st.add_argument("--config", help="read the daemon's address from its configuration")
    st.add_argument("--host", default="127.0.0.1")
    st.add_argument("--port", type=port, default=47700)
    st.add_argument(
        "--key", metavar="FILE", help="the daemon's key file (default: its config's key_file)"
    )
    st.add_argument("--timeout", type=float, default=1.0)
    st.add_argument(
        "--json", action="store_true", help="the whole answer: every counter, parts, completeness"
    )
    st.set_defaults(func=_cmd_status)

    bd = bsub.add_parser("daemon", help="glove read -> datagram sent: hrc-human vs the thesis loop")
    bd.add_argument("--seconds", type=float, default=20.0)
    bd.add_argument("--json", help="write the results as JSON here")
    bd.set_defaults(func=_cmd_bench_daemon)

    m = sub.add_parser(
        "demo", help="emulated glove (pty) + simulated hand -> hrc-human -> subscriber (loopback)"
    )
    m.add_argument("--seconds", type=float, default=5.0)
    m.add_argument("--every", type=int, default=20, help="print every Nth frame")
    m.add_argument("--seed", type=int, default=1)
    m.set_defaults(func=_cmd_demo)
    human_ops.register(sub)
    human_security.register(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    return run_main("hrc-human", build_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
