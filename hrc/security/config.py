"""The ``[security]`` section both daemons read (docs/security.md)."""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hrc.security.replay import DEFAULT_SESSIONS, DEFAULT_WINDOW


def _doc(text: str, unit: str = "") -> dict[str, Any]:
    return {"doc": text, "unit": unit} if unit else {"doc": text}


@dataclass(frozen=True, slots=True)
class SecurityConfig:
    """Datagram authentication: a pre-shared MAC key, or an explicit insecure mode."""

    #: The pre-shared MAC key (``hrc-robot keygen -o FILE``; mode 0600). "" = none.
    key_file: str = field(
        default="",
        metadata=_doc(
            "the pre-shared MAC key file (make one with `hrc-robot keygen -o FILE`; it must"
            ' be mode 0600); every datagram is sealed with it and must verify with it; `""`:'
            " no key, allowed only with `insecure = true`"
        ),
    )
    #: A second key also accepted, never sent with: rotation (docs/security.md).
    previous_key_file: str = field(
        default="",
        metadata=_doc(
            "a second key file that is accepted but never used to send: the old key"
            " right after a rotation, or the new one installed before the switch"
            ' (docs/security.md); `""`: none'
        ),
    )
    #: Run without authentication (CRC-32 trailers): loudly logged, shown in status.
    insecure: bool = field(
        default=False,
        metadata=_doc(
            "run WITHOUT authentication (CRC-32 trailers, anyone on the network can send):"
            " only for emulated set-ups on one host; logged as a WARNING at start and every"
            " minute and shown as INSECURE in status"
        ),
    )
    #: Sequence numbers below the highest seen that may still arrive (out of order) once.
    replay_window: int = field(
        default=DEFAULT_WINDOW,
        metadata=_doc(
            "sequence numbers below the highest seen per (peer, session) that may still"
            " arrive once; older or repeated ones are dropped (`drop_replay`)",
            "datagrams",
        ),
    )
    #: Streams (peer, session, kind) whose window is remembered.
    replay_sessions: int = field(
        default=DEFAULT_SESSIONS,
        metadata=_doc(
            "how many (peer, session) streams keep a replay window; the least recently"
            " used is forgotten first",
            "streams",
        ),
    )

    def __post_init__(self) -> None:
        if self.insecure and self.key_file:
            raise ValueError("insecure = true and a key_file contradict each other: pick one")
        if self.previous_key_file and not self.key_file:
            raise ValueError("previous_key_file needs a key_file (the key that sends)")
        if self.previous_key_file and self.previous_key_file == self.key_file:
            raise ValueError("previous_key_file is the same file as key_file")
        if not 16 <= self.replay_window <= 65536:
            raise ValueError(f"replay_window must be in 16..65536, got {self.replay_window}")
        if not 1 <= self.replay_sessions <= 4096:
            raise ValueError(f"replay_sessions must be in 1..4096, got {self.replay_sessions}")


def resolve_key_paths(cfg: SecurityConfig, base: Path) -> SecurityConfig:
    """Key file paths made absolute: relative ones are relative to the config's folder."""

    def absolute(p: str) -> str:
        if not p:
            return p
        q = Path(os.path.expanduser(p))
        return str(q if q.is_absolute() else (base / q).resolve())

    return dataclasses.replace(
        cfg, key_file=absolute(cfg.key_file), previous_key_file=absolute(cfg.previous_key_file)
    )


__all__ = ["SecurityConfig", "resolve_key_paths"]
