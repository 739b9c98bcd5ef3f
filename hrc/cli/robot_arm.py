"""hrc-robot subcommands: arm (registered by hrc.cli.robot).

``hrc-robot sim-arm`` runs the xArm controller emulator until SIGINT/SIGTERM,
printing its bound ports as one JSON line; with ``--record FILE`` (.csv or .npz)
it writes the command recording on exit and whenever it gets SIGUSR1.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import math
import signal
import sys
from pathlib import Path
from typing import Any

from hrc.cli.common import port_or_zero, print_json


def _report_ports(text: str) -> tuple[int, int, int]:
    parts = text.split(",")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError("give three ports: NORMAL,RICH,REAL")
    ports = tuple(port_or_zero(p.strip()) for p in parts)
    return ports[0], ports[1], ports[2]


def _non_negative(text: str) -> float:
    v = float(text)
    if not v >= 0:
        raise argparse.ArgumentTypeError("must be >= 0")
    return v


def _positive(text: str) -> float:
    v = float(text)
    if not v > 0:
        raise argparse.ArgumentTypeError("must be > 0")
    return v


def _record_path(text: str) -> Path:
    p = Path(text)
    if p.suffix.lower() not in (".csv", ".npz"):
        raise argparse.ArgumentTypeError("the recording must end in .csv or .npz")
    return p


async def _run_sim_arm(args: argparse.Namespace) -> int:
    from hrc.xarm.controller import ControllerConfig  # noqa: PLC0415
    from hrc.xarm.emulator import EmulatorConfig, XArmEmulator  # noqa: PLC0415
    from hrc.xarm.record import write_records  # noqa: PLC0415
    from hrc.xarm.sdk_ports import XArmPorts  # noqa: PLC0415

    if args.report_ports is None:
        # --port 0: every port free; otherwise the SDK's standard report ports.
        reports = (0, 0, 0) if args.port == 0 else (30001, 30002, 30003)
    else:
        reports = args.report_ports
    ctrl = ControllerConfig(
        speed_limit=math.radians(args.speed_limit_deg_s),
        latency_s=args.latency_ms / 1000.0,
        jitter_s=args.jitter_ms / 1000.0,
        seed=args.seed,
    )
    cfg = EmulatorConfig(host=args.host, ports=XArmPorts(args.port, *reports), controller=ctrl)
    emu = XArmEmulator(cfg)
    ports = await emu.start()
    print_json({"host": args.host} | ports.as_dict())
    sys.stdout.flush()

    loop = asyncio.get_running_loop()
    stop = asyncio.Event()

    def save() -> None:
        if args.record is not None:
            write_records(args.record, list(emu.controller.records))

    loop.add_signal_handler(signal.SIGINT, stop.set)
    loop.add_signal_handler(signal.SIGTERM, stop.set)
    loop.add_signal_handler(signal.SIGUSR1, save)
    try:
        if args.seconds is None:
            await stop.wait()
        else:
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(stop.wait(), args.seconds)
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGUSR1):
            loop.remove_signal_handler(sig)
        await emu.close()
        save()
    return 0


def _cmd_sim_arm(args: argparse.Namespace) -> int:
    return asyncio.run(_run_sim_arm(args))


def _cmd_bench_xarm(args: argparse.Namespace) -> int:
    from hrc.bench import xarm  # noqa: PLC0415

    result = xarm.run(args.commands)
    print(xarm.format_table(result))
    if args.json:
        Path(args.json).write_text(xarm.to_json(result) + "\n", encoding="utf-8")
    return 0


def register(sub: Any, bench: Any) -> None:
    """Add this topic's subcommands to ``sub`` and its benchmarks to ``bench``."""
    b = bench.add_parser("xarm", help="set_servo_angle_j through the real SDK against the emulator")
    b.add_argument("--commands", type=int, default=2000)
    b.add_argument("--json", help="write the results as JSON here")
    b.set_defaults(func=_cmd_bench_xarm)
    s = sub.add_parser(
        "sim-arm",
        help="xArm controller emulator that the unmodified xarm-python-sdk drives",
        description="Emulated xArm 6 controller: control port, report ports, command recording.",
    )
    s.add_argument("--host", default="127.0.0.1", help="address to listen on")
    s.add_argument("--port", type=port_or_zero, default=502, help="control port (0: a free port)")
    s.add_argument(
        "--report-ports",
        type=_report_ports,
        help="NORMAL,RICH,REAL report ports (default 30001,30002,30003; all free with --port 0)",
    )
    s.add_argument("--latency-ms", type=_non_negative, default=0.0, help="added to every reply")
    s.add_argument("--jitter-ms", type=_non_negative, default=0.0, help="uniform extra reply delay")
    s.add_argument(
        "--speed-limit-deg-s", type=_positive, default=180.0, help="joint speed limit (C24 above)"
    )
    s.add_argument("--seed", type=int, help="seed of the jitter generator")
    s.add_argument(
        "--record",
        type=_record_path,
        help="write the commands here (.csv or .npz) on exit and on SIGUSR1",
    )
    s.add_argument(
        "--seconds", type=_positive, help="stop after this long (default: run until signalled)"
    )
    s.set_defaults(func=_cmd_sim_arm)
