"""``hrc-human keygen``: the same key file as ``hrc-robot keygen`` (docs/security.md)."""

from __future__ import annotations

from typing import Any

from hrc.cli.robot_security import add_keygen


def register(sub: Any) -> None:
    add_keygen(sub)
