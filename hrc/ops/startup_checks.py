"""Start-up checks both daemons share: key files, files to write, addresses, extras.

Each check returns ``Problem`` records (empty when all is well) and never
raises for a bad configuration. They do no I/O beyond what a check needs:
reading the key files, statting a path and creating (then removing) a probe
file next to a file the daemon will write, binding a probe socket to port 0 of
an address the daemon will listen on (is it this host's?), importing an
optional package the configuration needs.
"""

from __future__ import annotations

import errno
import importlib
import os
import socket
import stat
import sys
import tempfile
from pathlib import Path
from typing import Final

from hrc.errors import ConfigError
from hrc.ops.problems import Problem, from_error
from hrc.security.config import SecurityConfig
from hrc.security.context import keys_of
from hrc.security.keyfile import read_key_file
from hrc.taps.config import TapsConfig

#: The user the shipped systemd units run the daemons as (systemd/hrc.sysusers.conf).
SERVICE_USER: Final[str] = "hrc"
#: What raises when an optional package is missing or cannot load its native library.
_IMPORT_ERRORS: Final = (ImportError, OSError, RuntimeError)


def import_error(module: str) -> str:
    """Why ``module`` cannot be imported ("" when it can)."""
    try:
        importlib.import_module(module)
    except _IMPORT_ERRORS as exc:
        return f"{type(exc).__name__}: {exc}"
    return ""


def pip_install(extra: str) -> str:
    """The command that installs an extra into the environment running this tool."""
    return f"{sys.executable} -m pip install 'hrc[{extra}]'"


# -- security ------------------------------------------------------------------


def _key_fix(path: str, tool: str) -> str:
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return (
            f"{tool} keygen -o {path} && chown {SERVICE_USER}: {path} (then copy it to the"
            " other host), or point key_file at the existing key"
        )
    except OSError:
        return f"make {path} readable by the daemon's user ({SERVICE_USER}), mode 0600"
    if stat.S_ISREG(st.st_mode) and stat.S_IMODE(st.st_mode) & 0o077:
        return f"chmod 600 {path}"
    return (
        f"write a new key with {tool} keygen -o NEW_FILE, copy it to both hosts over a"
        " secure channel and name it here (docs/security.md)"
    )


def security_problems(sec: SecurityConfig, file: str, tool: str) -> list[Problem]:
    """``run``'s rules for ``[security]``: a key (readable, private, well formed) or
    ``insecure = true`` said out loud. ``tool`` is the CLI named in the fixes."""
    if not sec.key_file:
        if sec.insecure:
            return []
        return [
            Problem(
                file,
                "security.key_file",
                "no key file and insecure is not set: datagrams would not be authenticated",
                f"{tool} keygen -o /etc/hrc/hrc.key, then key_file = \"/etc/hrc/hrc.key\""
                " (the same key on both hosts); or insecure = true for an emulated set-up",
            )
        ]
    out: list[Problem] = []
    for key in ("key_file", "previous_key_file"):
        path = getattr(sec, key)
        if not path:
            continue
        try:
            read_key_file(path)
        except ConfigError as exc:
            out.append(from_error(exc, file, f"security.{key}", _key_fix(path, tool)))
    if not out:
        try:
            keys_of(sec)  # what the daemon builds: also the two keys' ids must differ
        except ConfigError as exc:
            fix = f"make the new key with another id: {tool} keygen --id N -o FILE"
            out.append(from_error(exc, file, "security.previous_key_file", fix))
    return out


# -- files the daemon writes ------------------------------------------------------


def writable_problem(path: str, file: str, key: str) -> Problem | None:
    """Can the daemon create or append to ``path``? None if so."""
    p = Path(path)

    def problem(message: str, fix: str) -> Problem:
        return Problem(file, key, message, fix)

    change = f"or change {key.rpartition('.')[2]}"
    if p.is_dir():
        return problem(f"{p} is a directory, not a file to write", f"name a file in it, {change}")
    parent = p.parent
    if not parent.exists():
        return problem(
            f"directory {parent} does not exist",
            f"mkdir -p {parent} (writable by the daemon's user, {SERVICE_USER}), {change}",
        )
    if not parent.is_dir():
        return problem(f"{parent} is not a directory", change.removeprefix("or "))
    try:
        st = p.stat()
    except FileNotFoundError:
        st = None
    except OSError as exc:
        return problem(f"cannot stat {p}: {exc.strerror or exc}", change.removeprefix("or "))
    try:
        if st is None:
            # What the daemon will do: create a file there (the probe is removed at once).
            fd, probe = tempfile.mkstemp(prefix=".hrc-check-", dir=parent)
            os.close(fd)
            os.unlink(probe)
        elif stat.S_ISREG(st.st_mode):
            # O_APPEND and no write: the file is left exactly as it is.
            flags = os.O_WRONLY | os.O_APPEND | getattr(os, "O_CLOEXEC", 0)
            os.close(os.open(p, flags))
        elif not os.access(p, os.W_OK):
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES))
    except OSError as exc:
        what = f"cannot create files in {parent}" if st is None else f"cannot write {p}"
        return problem(
            f"{what}: {exc.strerror or exc}",
            f"make it writable by the daemon's user ({SERVICE_USER}), {change}",
        )
    return None


# -- addresses ---------------------------------------------------------------------


def local_address_error(host: str) -> str:
    """Why this host cannot listen on ``host`` ("" if it can): the address is
    not one of its interfaces', or does not resolve. A probe socket is bound to
    port 0 and closed at once; no datagram is sent."""
    try:
        infos = socket.getaddrinfo(host, 0, type=socket.SOCK_DGRAM)
    except (socket.gaierror, UnicodeError) as exc:
        return f"{host!r} does not resolve ({exc})"
    family, kind, proto, _, addr = infos[0]
    try:
        with socket.socket(family, kind, proto) as s:
            s.bind(addr)
    except OSError as exc:
        if exc.errno == errno.EADDRNOTAVAIL:
            return f"{host} is not an address of this host"
        return f"cannot listen on {host}: {exc.strerror or exc}"
    return ""


def address_problem(host: str, file: str, key: str, fix: str = "") -> Problem | None:
    why = local_address_error(host)
    if not why:
        return None
    return Problem(
        file,
        key,
        why,
        fix or "name an address of this host (ip -brief address), or 0.0.0.0 / :: for all",
    )


def split_endpoint(endpoint: str) -> tuple[str, int] | None:
    """``(host, port)`` of a zenoh locator ``tcp/HOST:PORT[#...]`` (``[v6]`` allowed);
    None for one without an address (``unixsock-stream/PATH``); ValueError if malformed."""
    proto, _, rest = endpoint.partition("/")
    if proto == "unixsock-stream":
        return None
    rest = rest.split("#", 1)[0].split("?", 1)[0]
    host, sep, port = rest.rpartition(":")
    if not sep or not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise ValueError(f"{endpoint!r} is not PROTO/HOST:PORT with a port in 1..65535")
    return host.removeprefix("[").removesuffix("]"), int(port)


# -- taps ------------------------------------------------------------------------

#: tap -> (the package its module imports, the extra that installs it).
TAP_PACKAGES: Final[dict[str, tuple[str, str]]] = {
    "mcap": ("mcap.writer", "mcap"),
    "lsl": ("pylsl", "lsl"),
    "zenoh": ("zenoh", "zenoh"),
}


def _zenoh_key(taps: TapsConfig) -> str:
    for key in ("zenoh_connect", "zenoh_listen"):
        if getattr(taps, key):
            return f"taps.{key}"
    return "taps.zenoh_scouting"


def tap_problems(taps: TapsConfig, file: str) -> list[Problem]:
    """What ``open_taps`` would refuse at start: a tap whose package is not
    installed, an MCAP file that cannot be written, a zenoh endpoint to listen
    on that is not this host's (or a malformed one)."""
    out: list[Problem] = []
    on = {"mcap": bool(taps.mcap_path), "lsl": taps.lsl, "zenoh": taps.zenoh}
    keys = {"mcap": "taps.mcap_path", "lsl": "taps.lsl", "zenoh": _zenoh_key(taps)}
    for tap, (module, extra) in TAP_PACKAGES.items():
        if not on[tap]:
            continue
        why = import_error(module)
        if why:
            out.append(
                Problem(
                    file,
                    keys[tap],
                    f"the {tap} tap needs {module.partition('.')[0]}, which cannot be"
                    f" imported ({why})",
                    f"{pip_install(extra)}, or turn the tap off",
                )
            )
    if taps.mcap_path:
        bad = writable_problem(taps.mcap_path, file, "taps.mcap_path")
        if bad is not None:
            out.append(bad)
    for key in ("zenoh_connect", "zenoh_listen"):
        for ep in getattr(taps, key):
            try:
                where = split_endpoint(ep)
            except ValueError as exc:
                out.append(Problem(file, f"taps.{key}", str(exc), "write it as tcp/HOST:PORT"))
                continue
            if key == "zenoh_listen" and where is not None:
                why = local_address_error(where[0])
                if why:
                    out.append(
                        Problem(
                            file,
                            f"taps.{key}",
                            f"{ep}: {why}",
                            "listen on an address of this host (tcp/0.0.0.0:PORT for all);"
                            " other hosts' addresses belong in zenoh_connect",
                        )
                    )
    return out


def dashboard_problem(enabled: bool, bind: str, file: str) -> Problem | None:
    """An enabled dashboard must listen on an address of this host."""
    if not enabled:
        return None
    host = bind.rpartition(":")[0].removeprefix("[").removesuffix("]")
    return address_problem(host, file, "dashboard.bind")


__all__ = [
    "SERVICE_USER",
    "TAP_PACKAGES",
    "address_problem",
    "dashboard_problem",
    "import_error",
    "local_address_error",
    "pip_install",
    "security_problems",
    "split_endpoint",
    "tap_problems",
    "writable_problem",
]
