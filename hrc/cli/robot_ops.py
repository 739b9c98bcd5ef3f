"""``hrc-robot check-config | status | doctor``: operating the robot daemon.

Exit codes (every hrc command): 0 success; 1 doctor found a failing check;
2 bad input (a file, an address) or a daemon that did not answer; 78 a daemon
configuration with problems (check-config and run: every problem, one line
each; ``hrc.ops.problems``); 130 interrupted.
"""

from __future__ import annotations

import argparse
import asyncio
import ipaddress
import json
from typing import Any

from hrc.cli.common import port
from hrc.errors import ConfigError, TransportError


def _load(path: str) -> Any:
    from hrc.robot.config import load_robot_config  # noqa: PLC0415

    return load_robot_config(path)


def _cmd_check_config(args: argparse.Namespace) -> int:
    from hrc.ops.problems import refuse  # noqa: PLC0415
    from hrc.ops.validate_robot import check_robot_file  # noqa: PLC0415
    from hrc.settings import dumps_toml, to_mapping  # noqa: PLC0415

    # `run`'s start-up validation, the same function: every problem, then exit 78.
    cfg, problems = check_robot_file(args.config)
    if problems or cfg is None:
        refuse(problems, args.config, "check-config")
    mapping = to_mapping(cfg)
    if args.json:
        print(json.dumps(mapping, indent=2))
    else:
        print("# effective hrc-robot configuration: defaults filled in, paths resolved")
        print(dumps_toml(mapping), end="")
    return 0


def status_address(bind_host: str, bind_port: int) -> tuple[str, int]:
    """Where to ask a daemon bound to ``bind_host:bind_port`` (a wildcard on loopback)."""
    if bind_port == 0:
        raise ConfigError(
            "is 0 (any free port): give --port (the daemon logs its port at start-up"
            " and shows it in `systemctl status hrc-robot`)",
            key="network.bind_port",
        )
    host = ipaddress.ip_address(bind_host)
    if host.is_unspecified:
        return ("::1" if host.version == 6 else "127.0.0.1"), bind_port
    return bind_host, bind_port


def _cmd_status(args: argparse.Namespace) -> int:
    from hrc.cli.status_output import show_status  # noqa: PLC0415
    from hrc.human.status_client import query_status_answer  # noqa: PLC0415
    from hrc.security import client_trailer, key_file_trailer  # noqa: PLC0415
    from hrc.wire import CRC32, Trailer  # noqa: PLC0415

    host, port = args.host, args.port
    trailer: Trailer = key_file_trailer(args.key) if args.key else CRC32
    if args.config:
        cfg = _load(args.config)
        if not args.key:
            trailer = client_trailer(cfg.security)  # the daemon's key: it drops CRC requests
        if port is None:
            net = cfg.network
            try:
                host, port = status_address(net.bind_host, net.bind_port)
            except ConfigError as exc:
                raise ConfigError(exc.problem, source=args.config, key=exc.key) from None
    if port is None:
        raise ConfigError("give --config FILE or --port N (the robot daemon's UDP port)")
    try:
        got = asyncio.run(query_status_answer(host, port, timeout_s=args.timeout, trailer=trailer))
    except TransportError:
        raise TransportError(
            f"no status from {host}:{port} within {args.timeout:g} s (is hrc-robot running"
            " there, is this host loopback or its network.human_host, and does this"
            " client use the daemon's key?)"
        ) from None
    return show_status(got, as_json=args.json, host=host, port=port)


def _cmd_doctor(args: argparse.Namespace) -> int:
    from hrc.ops.doctor import exit_code, format_report, report_json  # noqa: PLC0415
    from hrc.ops.doctor_robot import robot_checks  # noqa: PLC0415

    checks = robot_checks(_load(args.config), seconds=args.seconds, timeout_s=args.timeout)
    print(report_json(checks) if args.json else format_report(checks))
    return exit_code(checks)


def register(sub: Any, bench: Any) -> None:
    """Add check-config, status and doctor to ``sub`` (``bench``: none here)."""
    del bench
    cc = sub.add_parser(
        "check-config",
        help="run's start-up checks: every problem (exit 78), else the effective config",
    )
    cc.add_argument("--config", required=True, help="robot daemon configuration (TOML)")
    cc.add_argument("--json", action="store_true", help="print the effective config as JSON")
    cc.set_defaults(func=_cmd_check_config)

    st = sub.add_parser("status", help="ask a running robot daemon (CONTROL status, JSON)")
    st.add_argument("--config", help="read the daemon's address from its configuration")
    st.add_argument("--host", default="127.0.0.1")
    st.add_argument("--port", type=port, help="the daemon's UDP port (network.bind_port)")
    st.add_argument(
        "--key", metavar="FILE", help="the daemon's key file (default: its config's key_file)"
    )
    st.add_argument("--timeout", type=float, default=1.0)
    st.add_argument(
        "--json", action="store_true", help="the whole answer: every counter, parts, completeness"
    )
    st.set_defaults(func=_cmd_status)

    dr = sub.add_parser(
        "doctor", help="check this host for a session: RT limits, servo lateness, arm, peer"
    )
    dr.add_argument("--config", required=True, help="robot daemon configuration (TOML)")
    dr.add_argument(
        "--seconds", type=float, default=3.0, help="measure the servo loop this long (0: skip)"
    )
    dr.add_argument("--timeout", type=float, default=1.0, help="per network check")
    dr.add_argument("--json", action="store_true", help="the checks as JSON")
    dr.set_defaults(func=_cmd_doctor)
