"""What a daemon does with its ``[security]`` section at run time.

``load_security`` reads the key files (checked: ``hrc.security.keyfile``) into
a ``MacTrailer``, or, only with ``insecure = true``, falls back to CRC-32 and
says so loudly. ``Security.fresh`` is the replay check every receive path runs
after the trailer verified; ``Security.status`` is what status may show: the
mode and key id numbers, never a secret or a key file's path.
"""

from __future__ import annotations

import logging
import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Final

from hrc.errors import ConfigError
from hrc.security.config import SecurityConfig
from hrc.security.keyfile import KeyMaterial, read_key_file
from hrc.security.replay import ReplayGuard
from hrc.wire.trailer import CRC32, MacTrailer, Trailer

log = logging.getLogger("hrc.security")

INSECURE_WARNING: Final[str] = (
    "INSECURE: datagrams are NOT authenticated ([security] insecure = true): anyone who"
    " can reach this port can send FRAMEs and CONTROL; set [security] key_file"
    " (docs/security.md)"
)
_IMPLICIT_WARNING: Final[str] = (
    "INSECURE: no [security] key_file and insecure not set: datagrams are NOT"
    " authenticated; hrc-human run / hrc-robot run refuse this configuration"
)
#: Seconds between the insecure-mode warnings.
NAG_INTERVAL_S: Final[float] = 60.0
_SESSION_SEQ: Final = struct.Struct("<II")  # header bytes 8..15, both kinds
_MIN_HEADER: Final = 16


@dataclass
class InsecureNag:
    """Logs the insecure-mode WARNING when due: at start, then every ``interval_s``."""

    message: str
    interval_s: float = NAG_INTERVAL_S
    logger: logging.Logger = log
    _next: float | None = None
    count: int = 0

    def tick(self, now_s: float) -> bool:
        """Log if due; whether it logged."""
        if self._next is not None and now_s < self._next:
            return False
        self.logger.warning("%s", self.message)
        self.count += 1
        self._next = now_s + self.interval_s
        return True


@dataclass
class Security:
    """The trailer to use, the replay guard, and what status shows."""

    trailer: Trailer
    #: True when datagrams are not authenticated (CRC-32 trailers).
    insecure: bool
    #: False when insecure only because nothing was configured (the library default).
    explicit: bool = True
    guard: ReplayGuard | None = None
    nag: InsecureNag | None = None
    counters: dict[str, int] = field(default_factory=lambda: {"drop_replay": 0})

    @property
    def mode(self) -> str:
        return "INSECURE" if self.insecure else "mac"

    def fresh(self, peer_host: str, data: bytes | memoryview) -> bool:
        """After the trailer verified: is this datagram new? A replay is counted."""
        if self.guard is None or len(data) < _MIN_HEADER:
            return True
        session_id, seq = _SESSION_SEQ.unpack_from(data, 8)
        if self.guard.check(peer_host, session_id, data[3], seq) is None:
            return True
        self.counters["drop_replay"] += 1
        return False

    def tick(self, now_s: float) -> None:
        """Call periodically: the insecure-mode warning every minute."""
        if self.nag is not None:
            self.nag.tick(now_s)

    def status(self) -> dict[str, int | str | bool]:
        """Mode and key id numbers only: no secrets, no key file paths."""
        out: dict[str, int | str | bool] = {"mode": self.mode}
        if isinstance(self.trailer, MacTrailer):
            out["key_id"] = self.trailer.send_id
            out["accepted_key_ids"] = ",".join(map(str, self.trailer.key_ids))
        out["drop_replay"] = self.counters["drop_replay"]
        return out


def insecure_security(*, explicit: bool = True, now_s: float | None = None) -> Security:
    """CRC-32 trailers and a nag; logs the first warning at once when ``now_s`` is given."""
    nag = InsecureNag(INSECURE_WARNING if explicit else _IMPLICIT_WARNING)
    sec = Security(trailer=CRC32, insecure=True, explicit=explicit, nag=nag)
    if now_s is not None:
        sec.tick(now_s)
    return sec


def keys_of(cfg: SecurityConfig, read: Callable[[str], KeyMaterial] = read_key_file) -> MacTrailer:
    """The MAC trailer for a config with a key file; ``ConfigError`` on any defect."""
    current = read(cfg.key_file)
    keys = {current.key_id: current.secret}
    if cfg.previous_key_file:
        prev = read(cfg.previous_key_file)
        if prev.key_id == current.key_id:
            raise ConfigError(
                f"previous_key_file has the same key id {prev.key_id} as key_file: give the"
                " new key another id (hrc-robot keygen --id N)",
                source=cfg.previous_key_file,
            )
        keys[prev.key_id] = prev.secret
    return MacTrailer(keys, current.key_id)


def client_trailer(cfg: SecurityConfig) -> Trailer:
    """The trailer a local tool (status, doctor pings) talks to a daemon with.

    The daemon's own keys when its configuration names a key file (a file this
    user cannot read is a ``ConfigError`` naming it: run the tool as the
    daemon's user); CRC-32 for an insecure daemon. No replay guard, no nag.
    """
    return keys_of(cfg) if cfg.key_file else CRC32


def key_file_trailer(path: str) -> Trailer:
    """The trailer for a tool's ``--key FILE`` (checked like the daemons' key files)."""
    return keys_of(SecurityConfig(key_file=path))


def load_security(cfg: SecurityConfig, *, now_s: float | None = None) -> Security:
    """The run-time security of a daemon; logs the insecure warning at once if insecure."""
    if not cfg.key_file:
        return insecure_security(explicit=cfg.insecure, now_s=now_s)
    return Security(
        trailer=keys_of(cfg),
        insecure=False,
        guard=ReplayGuard(cfg.replay_window, cfg.replay_sessions),
    )


def require_explicit(cfg: SecurityConfig, source: str = "") -> None:
    """The daemons' ``run`` commands: a key, or ``insecure = true`` said out loud."""
    if not cfg.key_file and not cfg.insecure:
        raise ConfigError(
            "no key_file: set [security] key_file (make one with hrc-robot keygen -o FILE),"
            " or insecure = true to run unauthenticated",
            source=source,
            key="security",
        )


__all__ = [
    "INSECURE_WARNING",
    "NAG_INTERVAL_S",
    "InsecureNag",
    "Security",
    "client_trailer",
    "insecure_security",
    "key_file_trailer",
    "keys_of",
    "load_security",
    "require_explicit",
]
