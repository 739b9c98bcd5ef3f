"""``hrc-human doctor``: check the glove PC before a session (exit 1 on a failure)."""

from __future__ import annotations

import argparse
from typing import Any

from hrc.errors import ConfigError


def _peer(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}")
    return host.strip("[]"), int(port)


def _cmd_doctor(args: argparse.Namespace) -> int:
    from hrc.human.config import load_human_config  # noqa: PLC0415
    from hrc.ops.doctor import exit_code, format_report, report_json  # noqa: PLC0415
    from hrc.ops.doctor_human import human_checks  # noqa: PLC0415

    if not args.config:
        raise ConfigError("give --config FILE (the human daemon's configuration)")
    checks = human_checks(load_human_config(args.config), peer=args.peer, timeout_s=args.timeout)
    print(report_json(checks) if args.json else format_report(checks))
    return exit_code(checks)


def register(sub: Any) -> None:
    dr = sub.add_parser("doctor", help="check this host for a session: glove device, Vicon, peers")
    dr.add_argument("--config", required=True, help="human daemon configuration (TOML)")
    dr.add_argument("--peer", type=_peer, help="also ask the robot daemon at HOST:PORT")
    dr.add_argument("--timeout", type=float, default=1.0, help="per network check")
    dr.add_argument("--json", action="store_true", help="the checks as JSON")
    dr.set_defaults(func=_cmd_doctor)
