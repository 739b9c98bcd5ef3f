"""Load a daemon configuration and report every bad key, not just the first.

``hrc.settings.load_toml`` stops at the first defect (one ``ConfigError``).
``load_collecting`` calls it, and when the file parsed but a key was bad, it
takes that key out of the parsed table and builds again, until the rest builds
or a defect cannot be taken out (a missing required key, a bad table as a
whole): each round finds the next bad key. A key taken out falls back to its
default, so the config returned (when the rest built) is good enough for the
checks that follow, and no defect is reported twice.
"""

from __future__ import annotations

import re
import tomllib
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, Final, TypeVar

from hrc.errors import ConfigError
from hrc.ops.problems import Problem, from_error
from hrc.settings import from_mapping, load_toml

T = TypeVar("T")

#: Bad keys reported from one file at most (a file of garbage stays readable).
MAX_PROBLEMS: Final[int] = 50
_INDEX: Final = re.compile(r"^(?P<name>[^\[\]]*)(?P<idx>(?:\[\d+\])*)$")


def _fix(key: str, message: str, reference: str) -> str:
    if "unknown key" in message:
        return f"remove it or correct its spelling (every key: {reference})"
    if "missing required key" in message:
        return f"add it (every key, its type and meaning: {reference})"
    if not key:
        return "correct the file (a TOML syntax error names its line and column)"
    return f"correct the value (every key, its type and range: {reference})"


def problem(exc: ConfigError, file: str, reference: str) -> Problem:
    """A loader error as a ``Problem`` with a fix pointing at the key reference."""
    p = from_error(exc, file)
    return Problem(p.file, p.key, p.message, p.fix or _fix(p.key, p.message, reference))


def _path(key: str) -> list[str | int] | None:
    """``sensors[0].id`` -> ``["sensors", 0, "id"]``; None if it is not a plain key path."""
    out: list[str | int] = []
    for part in key.split("."):
        m = _INDEX.match(part)
        if m is None:
            return None
        if m.group("name"):
            out.append(m.group("name"))
        out.extend(int(i) for i in re.findall(r"\d+", m.group("idx")))
    return out


def prune(data: dict[str, Any], key: str) -> bool:
    """Remove the value at ``key`` from ``data`` if it is a leaf (not a table);
    whether it was removed."""
    path = _path(key)
    if not path:
        return False
    node: Any = data
    for step in path[:-1]:
        try:
            node = node[step]
        except (KeyError, IndexError, TypeError):
            return False
    last = path[-1]
    try:
        value = node[last]
    except (KeyError, IndexError, TypeError):
        return False  # a missing required key: nothing to take out
    if isinstance(value, Mapping) or (
        isinstance(value, list) and any(isinstance(v, Mapping) for v in value)
    ):
        return False  # a table (or array of tables) as a whole: its keys are unknown
    del node[last]
    return True


def load_collecting(
    path: str, cls: type[T], *, reference: str
) -> tuple[T | None, list[Problem]]:
    """``(config, problems)``: the config (None when it cannot be built even
    without the bad keys) and every bad key found. ``reference`` names the key
    reference the fixes point at (docs/configuration-robot.md)."""
    try:
        return load_toml(path, cls), []
    except ConfigError as exc:
        first = exc
    problems = [problem(first, path, reference)]
    if not first.key:
        return None, problems  # unreadable, not TOML: nothing to build on
    try:
        data = tomllib.loads(Path(path).read_bytes().decode("utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError, RecursionError):
        return None, problems
    seen = {first.key}
    key = first.key
    while len(problems) < MAX_PROBLEMS and prune(data, key):
        try:
            return from_mapping(cls, data, source=path), problems
        except ConfigError as exc:
            if not exc.key or exc.key in seen:
                break  # taking a key out uncovered a defect of the whole: stop here
            seen.add(exc.key)
            problems.append(problem(exc, path, reference))
            key = exc.key
        except RecursionError:
            break
    return None, problems




def apply_overrides(
    cfg: T, adjust: Callable[[T], T] | None, path: str, reference: str
) -> tuple[T, Problem | None]:
    """``run``'s command-line overrides on ``cfg``; a refused override is a problem
    of the command line, not of the file."""
    if adjust is None:
        return cfg, None
    try:
        return adjust(cfg), None
    except (ConfigError, ValueError) as exc:
        err = exc if isinstance(exc, ConfigError) else ConfigError(str(exc))
        return cfg, problem(err, f"{path} (command line)", reference)


__all__ = ["MAX_PROBLEMS", "apply_overrides", "load_collecting", "problem", "prune"]
