"""``hrc-robot capture-to-mcap``: a session capture as an MCAP log (docs/ecosystem.md)."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from hrc.cli.common import warn_truncated
from hrc.errors import ConfigError, NothingFoundError


def _cmd_capture_to_mcap(args: argparse.Namespace) -> int:
    from pathlib import Path  # noqa: PLC0415

    from hrc.taps.capture import capture_to_mcap  # noqa: PLC0415

    out = Path(args.output)
    if out.exists() and not args.force:
        raise ConfigError("exists: never overwritten without --force", source=str(out))
    from hrc.security import key_file_trailer  # noqa: PLC0415

    key = key_file_trailer(args.key) if args.key else None
    cut: list[str] = []
    counts = capture_to_mcap(args.capture, out, key, warn=cut.append)
    for w in cut:
        warn_truncated("hrc-robot", args.capture, w, f"{counts['records']} records")
    topics = {k: v for k, v in sorted(counts.items()) if k.startswith("/")}
    other = {k: v for k, v in sorted(counts.items()) if not k.startswith("/")}
    print(f"{out}: " + ", ".join(f"{k} {v}" for k, v in topics.items()))
    if counts["unverified"]:
        print(
            f"  {counts['unverified']} MAC datagrams decoded UNVERIFIED (no --key):"
            " their sender is not authenticated",
            file=sys.stderr,
        )
    if other:
        print("  " + ", ".join(f"{k} {v}" for k, v in other.items()), file=sys.stderr)
    if not topics:
        raise NothingFoundError(
            f"no hrc records in {args.capture} ({counts['records']} records read):"
            f" {out} holds no message"
        )
    return 0


def register(sub: Any, bench: Any) -> None:
    """Add ``capture-to-mcap`` to ``sub`` (no benchmarks)."""
    c = sub.add_parser(
        "capture-to-mcap",
        help="decode a session capture (glove, mocap, FRAME/CONTROL) into an MCAP log",
    )
    c.add_argument("capture", help="pcap/pcapng session capture (hrc-human run --capture)")
    c.add_argument("-o", "--output", required=True, help="the .mcap file to write")
    c.add_argument("--force", action="store_true", help="overwrite an existing output")
    c.add_argument(
        "--key",
        metavar="FILE",
        help="verify MAC datagrams with this key file (without: decoded, marked unverified)",
    )
    c.set_defaults(func=_cmd_capture_to_mcap)
