"""hrc-robot subcommands: train (registered by hrc.cli.robot)."""

from __future__ import annotations

from typing import Any


def register(sub: Any, bench: Any) -> None:
    """Add this topic's subcommands to ``sub`` and its benchmarks to ``bench``."""
    del sub, bench
