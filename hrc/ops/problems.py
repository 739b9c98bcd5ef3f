"""Configuration problems found before a daemon starts, as records and lines.

A ``Problem`` is one defect of a daemon's configuration: the file, the dotted
key, what is wrong and how to fix it. The start-up validations
(``hrc.ops.validate_human`` / ``hrc.ops.validate_robot``) return every problem
they find instead of stopping at the first; ``hrc-human`` / ``hrc-robot``
``check-config`` and ``run`` print them one line each::

    /etc/hrc/robot.toml: [security] key_file: /etc/hrc/hrc.key: the key file does not exist
    (fix: hrc-robot keygen -o /etc/hrc/hrc.key && chown hrc: /etc/hrc/hrc.key)

(one line), then end with ``ConfigProblemsError``, exit status ``EXIT_CONFIG``
(78, sysexits' ``EX_CONFIG``): the units' ``RestartPreventExitStatus=78`` keeps
systemd from restarting a daemon whose configuration cannot work.
"""

from __future__ import annotations

import re
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar, Final, NoReturn, TextIO

from hrc.errors import ConfigError

#: sysexits.h EX_CONFIG: the exit status of a configuration a daemon cannot start with.
EXIT_CONFIG: Final[int] = 78

# Messages of the existing checks that carry their own fix ("...; fix: chmod 600 F",
# "... (make one with: hrc-robot keygen -o F)"): the fix is split off and shown once.
_FIX_RE: Final = re.compile(r"(?:;\s*fix:\s*(?P<a>.+)|\s*\(make one with:\s*(?P<b>[^()]+)\))$")


@dataclass(frozen=True, slots=True)
class Problem:
    """One defect: ``file`` (the config), ``key`` (dotted, "" for the whole file)."""

    file: str
    key: str
    message: str
    fix: str = ""

    @property
    def section(self) -> str:
        return self.key.rpartition(".")[0]

    def line(self) -> str:
        """``FILE: [section] key: message (fix: ...)``, always one line."""
        section, _, name = self.key.rpartition(".")
        where = f"[{section}] {name}" if section else name
        text = f"{self.file}: {where}: {self.message}" if where else f"{self.file}: {self.message}"
        if self.fix:
            text += f" (fix: {self.fix})"
        return " ".join(text.split())


def split_fix(message: str) -> tuple[str, str]:
    """``(message, fix)``: a fix written into ``message`` is taken out of it."""
    m = _FIX_RE.search(message)
    if m is None:
        return message, ""
    return message[: m.start()].rstrip(" ;"), (m.group("a") or m.group("b") or "").strip()


def from_error(exc: ConfigError, file: str, key: str = "", fix: str = "") -> Problem:
    """A ``Problem`` from a ``ConfigError`` raised by one of the existing checks.

    ``key`` is the config key the check was about (default: the error's own);
    an error about another file (a model, a key file) names that file first.
    """
    message, own_fix = split_fix(exc.problem)
    inner = exc.key if key and exc.key and exc.key != key else ""
    prefix = ": ".join(p for p in (exc.source if exc.source != file else "", inner) if p)
    return Problem(
        file=file,
        key=key or exc.key,
        message=f"{prefix}: {message}" if prefix else message,
        fix=fix or own_fix,
    )


def summary(problems: Sequence[Problem], file: str) -> str:
    n = len(problems)
    return f"{file}: {n} configuration problem{'s' if n != 1 else ''}"


class ConfigProblemsError(ConfigError):
    """A configuration with problems: its message is the summary line (the
    problems themselves were printed before it, one line each)."""

    exit_code: ClassVar[int] = EXIT_CONFIG

    def __init__(self, problems: Sequence[Problem], file: str, what: str = "") -> None:
        self.problems = tuple(problems)
        text = summary(self.problems, file)
        super().__init__(f"{what}: {text}" if what else text)


def refuse(
    problems: Sequence[Problem], file: str, what: str, stream: TextIO | None = None
) -> NoReturn:
    """Print each problem as one line (stderr: the journal under systemd), then
    raise ``ConfigProblemsError``: the command ends with its summary, exit 78."""
    out = stream if stream is not None else sys.stderr
    for p in problems:
        print(p.line(), file=out)
    out.flush()
    raise ConfigProblemsError(problems, file, what)


__all__ = [
    "EXIT_CONFIG",
    "ConfigProblemsError",
    "Problem",
    "from_error",
    "refuse",
    "split_fix",
    "summary",
]
