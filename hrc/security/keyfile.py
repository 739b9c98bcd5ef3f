"""Pre-shared MAC key files: format, permission checks, generation (docs/security.md).

A key file is UTF-8 text: ``#`` comment lines, then exactly one line
``hrc-key-v1 ID HEX`` where ID is the key id 0..255 (it travels in every
trailer, so both hosts must agree on it) and HEX the 32-byte secret as 64 hex
digits. It must be a regular file that neither the group nor others may read
or write (``chmod 600``); anything else is a ``ConfigError`` naming the file
and the fix, so a leaked or half-written key never goes into service.
"""

from __future__ import annotations

import os
import secrets
import stat
from dataclasses import dataclass, field
from pathlib import Path
from typing import Final

from hrc.errors import ConfigError
from hrc.wire.trailer import MAC_KEY_SIZE

MAGIC_WORD: Final[str] = "hrc-key-v1"
_MAX_FILE: Final[int] = 4096  # a key file is ~200 bytes; refuse to slurp anything big


@dataclass(frozen=True, slots=True)
class KeyMaterial:
    """One key: its id (public, on the wire) and its secret (never logged)."""

    key_id: int
    secret: bytes = field(repr=False)
    source: str = ""

    def __post_init__(self) -> None:
        if not 0 <= self.key_id <= 255:
            raise ValueError(f"key id {self.key_id} is outside 0..255")
        if len(self.secret) != MAC_KEY_SIZE:
            raise ValueError(f"key is {len(self.secret)} bytes, must be {MAC_KEY_SIZE}")


def format_key(key: KeyMaterial) -> str:
    """The key file's text for ``key``."""
    return (
        f"# hrc datagram MAC key, id {key.key_id}. SECRET: keep it mode 0600, never commit it.\n"
        "# Copy it to both hosts over a secure channel (docs/security.md).\n"
        f"{MAGIC_WORD} {key.key_id} {key.secret.hex()}\n"
    )


def parse_key_text(text: str, source: str = "") -> KeyMaterial:
    """The key in a key file's text; a malformed one raises ``ConfigError``."""
    lines = [ln.strip() for ln in text.splitlines()]
    lines = [ln for ln in lines if ln and not ln.startswith("#")]
    if len(lines) != 1:
        raise ConfigError(
            f"a key file holds exactly one '{MAGIC_WORD} ID HEX' line, found {len(lines)}"
            " (make one with: hrc-robot keygen -o FILE)",
            source=source,
        )
    parts = lines[0].split()
    if len(parts) != 3 or parts[0] != MAGIC_WORD:
        raise ConfigError(f"expected '{MAGIC_WORD} ID HEX', got another line", source=source)
    if not parts[1].isdigit() or not 0 <= int(parts[1]) <= 255:
        raise ConfigError("the key id must be an integer in 0..255", source=source)
    hexkey = parts[2]
    if len(hexkey) != 2 * MAC_KEY_SIZE:
        raise ConfigError(
            f"wrong key length: {len(hexkey)} hex digits, a key is {2 * MAC_KEY_SIZE}"
            f" ({MAC_KEY_SIZE} bytes)",
            source=source,
        )
    try:
        secret = bytes.fromhex(hexkey)
    except ValueError:
        raise ConfigError("the key is not hexadecimal", source=source) from None
    return KeyMaterial(int(parts[1]), secret, source)


def check_key_permissions(path: Path, st: os.stat_result) -> None:
    """Refuse anything but a regular file private to its owner."""
    if not stat.S_ISREG(st.st_mode):
        raise ConfigError("the key file is not a regular file", source=str(path))
    loose = stat.S_IMODE(st.st_mode) & 0o077
    if loose:
        raise ConfigError(
            f"the key file is accessible to group or others (mode {stat.S_IMODE(st.st_mode):04o});"
            f" fix: chmod 600 {path}",
            source=str(path),
        )


def read_key_file(path: str | os.PathLike[str]) -> KeyMaterial:
    """Read and check a key file; every defect is a ``ConfigError`` naming it."""
    p = Path(path)
    try:
        # O_NOFOLLOW-free on purpose: a symlink to a private file is fine; fstat checks the target.
        fd = os.open(p, os.O_RDONLY | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise ConfigError(
            f"the key file does not exist (make one with: hrc-robot keygen -o {p})", source=str(p)
        ) from None
    except OSError as exc:
        raise ConfigError(
            f"cannot read the key file: {exc.strerror or exc}", source=str(p)
        ) from None
    try:
        check_key_permissions(p, os.fstat(fd))
        data = os.read(fd, _MAX_FILE + 1)
    finally:
        os.close(fd)
    if len(data) > _MAX_FILE:
        raise ConfigError(f"the key file is larger than {_MAX_FILE} bytes", source=str(p))
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise ConfigError("the key file is not UTF-8 text", source=str(p)) from None
    return parse_key_text(text, str(p))


def new_key(key_id: int) -> KeyMaterial:
    """A fresh random key from the OS's CSPRNG."""
    return KeyMaterial(key_id, secrets.token_bytes(MAC_KEY_SIZE))


def generate_key_file(path: str | os.PathLike[str], key_id: int = 1) -> KeyMaterial:
    """Write a new key to ``path`` with mode 0600; never overwrites an existing file."""
    key = new_key(key_id)
    p = Path(path)
    try:
        # O_EXCL: an existing key (maybe in service) is never replaced by accident;
        # 0o600 at creation, so the secret is never briefly readable by others.
        fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0), 0o600)
    except FileExistsError:
        raise ConfigError(
            "exists already; remove it first or pick another name", source=str(p)
        ) from None
    except OSError as exc:
        raise ConfigError(
            f"cannot create the key file: {exc.strerror or exc}", source=str(p)
        ) from None
    try:
        os.fchmod(fd, 0o600)  # the umask may only remove bits, but be explicit
        os.write(fd, format_key(key).encode("ascii"))
        os.fsync(fd)
    finally:
        os.close(fd)
    return KeyMaterial(key.key_id, key.secret, str(p))


__all__ = [
    "MAGIC_WORD",
    "KeyMaterial",
    "check_key_permissions",
    "format_key",
    "generate_key_file",
    "new_key",
    "parse_key_text",
    "read_key_file",
]
