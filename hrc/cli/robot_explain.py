"""``hrc-robot explain``: follow the robot's explanation records live (docs/explanations.md).

Listens where the robot daemon's ``[explain] send_to`` points and prints one
line per record (``--json``: the record as JSON). Anything else arriving there
(other datagrams, damaged ones) is counted, never printed as a record, and
summarised on stderr at exit.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
from collections import Counter
from typing import Any, TextIO

from hrc.errors import ConfigError, DecodeError
from hrc.wire.trailer import Trailer

DEFAULT_LISTEN = "127.0.0.1:47710"


def host_port(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}")
    return host or "127.0.0.1", int(port)


class ExplanationPrinter(asyncio.DatagramProtocol):
    """Decodes each datagram; explanation records go to ``out``, the rest is counted."""

    def __init__(
        self,
        out: TextIO,
        *,
        as_json: bool,
        limit: int | None = None,
        key: Trailer | None = None,
    ) -> None:
        self.out = out
        self.key = key  # verifies MAC explanations; without it they count as unverified
        self.as_json = as_json
        self.limit = limit
        self.counts: Counter[str] = Counter()
        self.done = asyncio.Event()

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        from hrc.robot.explain import ExplanationRecord  # noqa: PLC0415
        from hrc.wire import ControlDatagram, Explanation  # noqa: PLC0415
        from hrc.wire.observe import Check, decode_observed  # noqa: PLC0415

        try:
            seen = decode_observed(data, self.key)
        except DecodeError as exc:
            self.counts[f"invalid_{exc.reason}"] += 1
            return
        d = seen.datagram
        if seen.check is Check.UNVERIFIED:
            self.counts["unverified"] += 1
        if not (isinstance(d, ControlDatagram) and isinstance(d.message, Explanation)):
            self.counts["other"] += 1
            return
        try:
            rec = ExplanationRecord.from_message(d.message)
        except ValueError:
            self.counts["invalid_event"] += 1
            return
        self.counts["records"] += 1
        if self.as_json:
            body = {
                "src": f"{addr[0]}:{addr[1]}",
                "session_id": d.session_id,
                "check": str(seen.check),
            } | rec.as_dict()
            self.out.write(json.dumps(body, ensure_ascii=False) + "\n")
        else:
            mark = " (unverified)" if seen.check is Check.UNVERIFIED else ""
            self.out.write(rec.line() + mark + "\n")
        self.out.flush()
        if self.limit is not None and self.counts["records"] >= self.limit:
            self.done.set()


async def follow(
    host: str,
    port: int,
    out: TextIO,
    *,
    as_json: bool = False,
    seconds: float | None = None,
    count: int | None = None,
    key: Trailer | None = None,
) -> Counter[str]:
    """Print records arriving on ``host:port`` until ``seconds`` or ``count`` records."""
    loop = asyncio.get_running_loop()
    printer = ExplanationPrinter(out, as_json=as_json, limit=count, key=key)
    try:
        transport, _ = await loop.create_datagram_endpoint(lambda: printer, local_addr=(host, port))
    except OSError as exc:
        raise ConfigError(f"cannot listen on {host}:{port}: {exc.strerror or exc}") from None
    try:
        await asyncio.wait_for(printer.done.wait(), seconds)
    except TimeoutError:
        pass
    finally:
        transport.close()
    return printer.counts


def _cmd_explain(args: argparse.Namespace) -> int:
    from hrc.security import key_file_trailer  # noqa: PLC0415

    host, port = args.listen
    key = key_file_trailer(args.key) if args.key else None
    try:
        counts = asyncio.run(
            follow(
                host,
                port,
                sys.stdout,
                as_json=args.json,
                seconds=args.seconds,
                count=args.count,
                key=key,
            )
        )
    except KeyboardInterrupt:
        return 0
    if counts["unverified"]:
        print(
            f"{counts['unverified']} MAC-sealed datagrams shown UNVERIFIED (no --key)",
            file=sys.stderr,
        )
    ignored = {k: v for k, v in counts.items() if k not in {"records", "unverified"}}
    if ignored:
        print(f"ignored: {dict(sorted(ignored.items()))}", file=sys.stderr)
    return 0


def register(sub: Any, bench: Any) -> None:
    """Add ``explain`` to ``sub`` (no benchmarks)."""
    del bench
    e = sub.add_parser(
        "explain", help="follow the robot's explanation records live (decisions, actions)"
    )
    e.add_argument(
        "--listen",
        type=host_port,
        default=host_port(DEFAULT_LISTEN),
        help=f"where [explain] send_to points (default {DEFAULT_LISTEN})",
    )
    e.add_argument("--json", action="store_true", help="one JSON object per record")
    e.add_argument(
        "--key",
        metavar="FILE",
        help="verify MAC-sealed explanations with this key file (without: shown as unverified)",
    )
    e.add_argument("--seconds", type=float, help="stop after this long (default: never)")
    e.add_argument("--count", type=int, help="stop after this many records")
    e.set_defaults(func=_cmd_explain)
