"""Authenticated datagrams: key files, the replay window, the daemons' security set-up.

``load_security(config)`` turns a ``[security]`` section into a ``Security``:
the trailer to seal and verify with (a keyed MAC, or CRC-32 only when the
configuration says ``insecure = true``), the replay guard and what status may
show. docs/security.md is the operator's guide; protocol/SPEC.md section 4.2
the wire format.
"""

from __future__ import annotations

from hrc.security.config import SecurityConfig
from hrc.security.context import (
    INSECURE_WARNING,
    InsecureNag,
    Security,
    client_trailer,
    key_file_trailer,
    load_security,
)
from hrc.security.keyfile import KeyMaterial, generate_key_file, read_key_file
from hrc.security.replay import ReplayGuard, ReplayWindow

__all__ = [
    "INSECURE_WARNING",
    "InsecureNag",
    "KeyMaterial",
    "ReplayGuard",
    "ReplayWindow",
    "Security",
    "SecurityConfig",
    "client_trailer",
    "generate_key_file",
    "key_file_trailer",
    "load_security",
    "read_key_file",
]
