"""``hrc-robot``: the robot-side daemon and its tools."""

from __future__ import annotations

import argparse
import asyncio
import sys
from collections.abc import Sequence
from typing import Any

from hrc.cli import (
    robot_arm,
    robot_demos,
    robot_explain,
    robot_gep,
    robot_ops,
    robot_plan,
    robot_reliability,
    robot_security,
    robot_taps,
    robot_train,
)
from hrc.cli.common import (
    base_parser,
    port,
    port_or_zero,
    print_json,
    run_main,
    warn_truncated,
)
from hrc.errors import DecodeError, NothingFoundError, TransportError
from hrc.taps.config import add_tap_arguments, apply_tap_arguments
from hrc.wire.trailer import Trailer

_KEY_HELP = (
    "verify MAC datagrams with this key file; without it they are decoded and"
    ' marked "check": "unverified". With a key, a CRC-32 datagram is "valid": false'
    ' ("not_authenticated")'
)


def datagram_json(data: bytes, key: Trailer | None = None) -> dict[str, Any]:
    """One datagram as JSON, never an exception.

    ``check`` says ``crc32``, ``mac`` (verified with ``key``) or ``unverified``
    (a MAC trailer and no key: decoded, sender not authenticated);
    ``authenticated`` is true only for a verified MAC. With a ``key``, only
    authenticated datagrams are ``valid``: a CRC-32 one is decoded but marked
    ``"valid": false, "reason": "not_authenticated"`` (the daemons drop it too).
    A datagram that does not decode is ``valid: false`` with its ``reason``.
    """
    from hrc.wire import ControlDatagram, TrailerKind  # noqa: PLC0415
    from hrc.wire.jsonform import control_json, frame_json  # noqa: PLC0415
    from hrc.wire.observe import Check, decode_observed  # noqa: PLC0415

    def invalid(reason: str, detail: str) -> dict[str, Any]:
        return {
            "valid": False,
            "reason": reason,
            "detail": detail,
            "size": len(data),
            "authenticated": False,
        }

    try:
        seen = decode_observed(data, key)
        d, kind = seen.datagram, TrailerKind(data[5])
        if isinstance(d, ControlDatagram):
            out = control_json(d, data, "", canonical=True, trailer_kind=kind)
        else:
            out = frame_json(d, data, "", kind)
    except DecodeError as exc:
        return invalid(exc.reason, exc.detail)
    except ValueError as exc:  # decoded, but a value JSON cannot carry (a decoder gap)
        return invalid("unrepresentable", str(exc))
    for k in ("description", "canonical"):
        out.pop(k, None)
    out["check"] = str(seen.check)
    out["authenticated"] = seen.check is Check.MAC
    if key is not None and seen.check is not Check.MAC:
        out["valid"] = False
        out["reason"] = "not_authenticated"
        out["detail"] = f"{seen.check} trailer: a key was given and the sender is not authenticated"
    return out


def _key_arg(args: argparse.Namespace) -> Trailer | None:
    from hrc.security import key_file_trailer  # noqa: PLC0415

    return key_file_trailer(args.key) if args.key else None


def _is_hrc(payload: bytes) -> bool:
    from hrc.wire.constants import MAGIC  # noqa: PLC0415

    return payload[:2] == MAGIC


def _cmd_decode_udp(args: argparse.Namespace) -> int:
    from hrc.capture import open_capture  # noqa: PLC0415
    from hrc.capture.demux import UdpDemux, endpoint  # noqa: PLC0415

    key = _key_arg(args)
    demux = UdpDemux()
    found = 0
    cut: list[str] = []
    with open_capture(args.capture, warn=cut.append) as reader:
        for rec in reader:
            pkt = demux.feed(rec)
            if pkt is None or (args.port and args.port not in (pkt.sport, pkt.dport)):
                continue
            found += _is_hrc(pkt.payload)
            where = {"t": rec.t, "src": endpoint(pkt.src, pkt.sport)}
            where["dst"] = endpoint(pkt.dst, pkt.dport)
            print_json(where | datagram_json(pkt.payload, key))
    stats = demux.stats
    if stats.skipped["fragment"]:  # a datagram split by IP is not shown: say so
        print(
            f"hrc-robot: {stats.skipped['fragment']} IP fragments skipped (not reassembled)",
            file=sys.stderr,
        )
    for w in cut:
        warn_truncated("hrc-robot", args.capture, w, f"{stats.packets} records")
    if not found:
        port = f" to or from port {args.port}" if args.port else ""
        raise NothingFoundError(f"no hrc datagrams{port} in {args.capture} ({stats.describe()})")
    return 0


class _Printer(asyncio.DatagramProtocol):
    def __init__(self, key: Trailer | None) -> None:
        self.key = key

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        from hrc.capture.demux import endpoint  # noqa: PLC0415

        print_json({"src": endpoint(addr[0], addr[1])} | datagram_json(data, self.key))
        sys.stdout.flush()


async def _listen(host: str, port: int, seconds: float | None, key: Trailer | None = None) -> None:
    loop = asyncio.get_running_loop()
    try:
        transport, _ = await loop.create_datagram_endpoint(
            lambda: _Printer(key), local_addr=(host, port)
        )
    except OSError as exc:
        from hrc.capture.demux import endpoint  # noqa: PLC0415

        why = exc.strerror or str(exc)
        raise TransportError(f"cannot bind UDP {endpoint(host, port)}: {why}") from None
    try:
        await asyncio.sleep(seconds if seconds is not None else float("inf"))
    finally:
        transport.close()


def _cmd_listen(args: argparse.Namespace) -> int:
    asyncio.run(_listen(args.host, args.port, args.seconds, _key_arg(args)))
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    import dataclasses  # noqa: PLC0415

    from hrc.ops.problems import refuse  # noqa: PLC0415
    from hrc.ops.validate_robot import check_robot_file  # noqa: PLC0415
    from hrc.robot.config import RobotConfig, SimArmConfig, XArmConfig  # noqa: PLC0415
    from hrc.robot.daemon import RobotDaemon  # noqa: PLC0415

    def overrides(cfg: RobotConfig) -> RobotConfig:
        if args.arm == "sim":
            cfg = dataclasses.replace(cfg, arm=SimArmConfig())
        elif args.arm == "xarm" or args.arm_host or args.arm_port:
            base = cfg.arm if isinstance(cfg.arm, XArmConfig) else XArmConfig()
            arm = dataclasses.replace(
                base,
                host=args.arm_host or base.host,
                control_port=args.arm_port if args.arm_port is not None else base.control_port,
            )
            cfg = dataclasses.replace(cfg, arm=arm)
        if args.dashboard:
            from hrc.dashboard.config import enable_at  # noqa: PLC0415

            cfg = dataclasses.replace(cfg, dashboard=enable_at(cfg.dashboard, args.dashboard))
        return dataclasses.replace(cfg, taps=apply_tap_arguments(cfg.taps, args))

    # check-config's validation, all of it, before anything starts (one line per problem).
    cfg, problems = check_robot_file(args.config, overrides)
    if problems or cfg is None:
        refuse(problems, args.config, "refusing to start")
    asyncio.run(RobotDaemon(cfg).run())
    return 0


def _cmd_bench_inference(args: argparse.Namespace) -> int:
    from pathlib import Path  # noqa: PLC0415

    from hrc.bench import inference  # noqa: PLC0415

    report = inference.run(steps=args.steps)
    print(inference.format_table(report))
    if args.json:
        Path(args.json).write_text(inference.to_json(report) + "\n", encoding="utf-8")
    return 0


def _cmd_bench_servo(args: argparse.Namespace) -> int:
    from pathlib import Path  # noqa: PLC0415

    from hrc.bench import servo  # noqa: PLC0415

    result = servo.run(seconds=args.seconds, load=args.load, rt=args.rt, rounds=args.rounds)
    print(servo.format_table(result))
    if args.json:
        Path(args.json).write_text(servo.to_json(result) + "\n", encoding="utf-8")
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from hrc.demo import main as demo_main  # noqa: PLC0415

    return demo_main()


def build_parser() -> argparse.ArgumentParser:
    p = base_parser("hrc-robot", "Robot-side daemon: FRAME datagrams -> intent -> arm motion.")
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run the robot-side daemon")
    r.add_argument("--config", required=True, help="robot daemon configuration (TOML)")
    r.add_argument("--arm", choices=("sim", "xarm"), help="override [arm] kind")
    r.add_argument("--arm-host", help="override [arm] host (the xArm, or hrc-robot sim-arm)")
    r.add_argument("--arm-port", type=port, help="override [arm] control_port")
    r.add_argument(
        "--dashboard", metavar="ADDR", help="serve the dashboard at HOST:PORT ([dashboard] bind)"
    )
    add_tap_arguments(r)
    r.set_defaults(func=_cmd_run)
    demo = sub.add_parser(
        "demo", help="the whole system emulated on this machine: stand, wave, stand, grab"
    )
    demo.set_defaults(func=_cmd_demo)
    d = sub.add_parser("decode-udp", help="decode hrc datagrams in a pcap/pcapng to JSON lines")
    d.add_argument(
        "capture",
        help="pcap/pcapng with UDP over IPv4/IPv6: raw IP, Ethernet, Linux cooked, loopback",
    )
    d.add_argument(
        "--port", type=port_or_zero, default=0, help="only datagrams to or from this port"
    )
    d.add_argument("--key", metavar="FILE", help=_KEY_HELP)
    d.set_defaults(func=_cmd_decode_udp)
    listen = sub.add_parser("listen", help="print every hrc datagram received on a UDP port")
    listen.add_argument("--host", default="127.0.0.1")
    listen.add_argument("--port", type=port, required=True)
    listen.add_argument("--seconds", type=float, help="stop after this long")
    listen.add_argument("--key", metavar="FILE", help=_KEY_HELP)
    listen.set_defaults(func=_cmd_listen)
    b = sub.add_parser("bench", help="benchmarks (measured against baselines in the same run)")
    bsub = b.add_subparsers(dest="bench", required=True)
    bi = bsub.add_parser("inference", help="one LSTM step: onnxruntime vs numpy vs PyTorch eager")
    bi.add_argument("--steps", type=int, default=5000)
    bi.add_argument("--json", help="write the results as JSON here")
    bi.set_defaults(func=_cmd_bench_inference)
    bs = bsub.add_parser("servo", help="250 Hz loop: ours vs sleep(0.004 - elapsed) vs cyclictest")
    bs.add_argument("--seconds", type=float, default=10.0)
    bs.add_argument("--load", action="store_true", help="keep one core busy while measuring")
    bs.add_argument("--rt", action="store_true", help="SCHED_FIFO + mlockall for the run")
    bs.add_argument(
        "--rounds",
        type=int,
        default=0,
        help="then N alternating 1 s slices of our loop and cyclictest (the p99 ratio)",
    )
    bs.add_argument("--json", help="write the results as JSON here")
    bs.set_defaults(func=_cmd_bench_servo)
    for topic in (
        robot_arm,
        robot_demos,
        robot_explain,
        robot_gep,
        robot_ops,
        robot_plan,
        robot_train,
        robot_reliability,
        robot_taps,
        robot_security,
    ):
        topic.register(sub, bsub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    return run_main("hrc-robot", build_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
