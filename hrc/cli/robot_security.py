"""``hrc-robot keygen`` (and ``hrc-human keygen``): a new MAC key file, mode 0600."""

from __future__ import annotations

import argparse
from typing import Any


def _cmd_keygen(args: argparse.Namespace) -> int:
    from hrc.security.keyfile import generate_key_file  # noqa: PLC0415

    key = generate_key_file(args.output, args.id)
    # The id is public (it is in every trailer); the secret is never printed.
    print(f"{key.source}: new MAC key id {key.key_id}, mode 0600; copy it to the other host")
    print("over a secure channel and set [security] key_file in both configs (docs/security.md)")
    return 0


def _key_id(text: str) -> int:
    if not text.isdigit() or not 0 <= int(text) <= 255:
        raise argparse.ArgumentTypeError(f"a key id is an integer in 0..255, got {text!r}")
    return int(text)


def add_keygen(sub: Any) -> None:
    """The ``keygen`` subcommand (both CLIs)."""
    k = sub.add_parser("keygen", help="write a new pre-shared MAC key file (mode 0600)")
    k.add_argument("-o", "--output", required=True, help="the key file; never overwritten")
    k.add_argument(
        "--id",
        type=_key_id,
        default=1,
        help="key id 0..255 (default 1); give each new key another id when rotating",
    )
    k.set_defaults(func=_cmd_keygen)


def register(sub: Any, bench: Any) -> None:
    """Add ``keygen`` to ``sub`` (no benchmarks)."""
    del bench
    add_keygen(sub)
