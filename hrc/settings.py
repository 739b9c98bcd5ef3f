"""Typed settings: TOML tables into frozen dataclasses, and back.

``load_toml(path, cls)`` reads a TOML file with ``tomllib`` and builds ``cls``
by introspecting its dataclass fields and their type hints, so a config class
is declared once (fields, types, defaults, ``__post_init__`` checks) and the
loader needs no per-class code. Supported annotations:

* nested dataclasses (a TOML table; fields with ``init=False`` are not keys);
  a class that is not a dataclass but has a ``from_dict(mapping)``
  classmethod parses its own table;
* unions of dataclasses told apart by their ``kind`` field: the table's
  ``kind`` picks the class whose ``kind`` default (or ``Literal``) matches;
* ``Literal[...]``, ``str``, ``bool``, ``int`` (64-bit, as TOML), ``float``
  (an integer is accepted; NaN and infinities are not; a bool never is a number);
* ``tuple[X, ...]`` and fixed ``tuple[X, Y]`` from TOML arrays, ``dict[str, X]``;
* ``X | None``: TOML has no null, so an absent key means the default and the
  empty string ``""`` means None (``capture_path = ""``, ``give_up_after_s = ""``).

Unknown keys, wrong types, missing required keys and a ``ValueError`` from the
class's own ``__post_init__`` all raise one ``ConfigError`` whose message names
the file and the dotted key: ``human.toml: glove.speed: must be positive``.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import os
import tomllib
import types
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, TypeVar, Union, cast, get_args, get_origin, get_type_hints

from hrc.errors import ConfigError

T = TypeVar("T")

_I64_MIN = -(1 << 63)
_I64_MAX = (1 << 63) - 1
_NONE = type(None)


class _ProblemError(Exception):
    """One bad value, raised deep in the conversion and given its file at the top."""

    def __init__(self, key: str, problem: str) -> None:
        super().__init__(problem)
        self.key = key
        self.problem = problem


def parse_toml(text: str, *, source: str) -> dict[str, Any]:
    """``text`` parsed by tomllib; every parse failure raises ``ConfigError`` naming ``source``."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"not valid TOML: {exc}", source=source) from None
    except RecursionError:
        # tomllib recurses once per nested array / inline table: hundreds of levels
        # exhaust the stack, which is hostile input, not a bug.
        raise ConfigError(
            "not valid TOML: arrays or inline tables nested too deep", source=source
        ) from None


def read_toml(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The TOML document at ``path``; unreadable, not UTF-8 or not TOML: ``ConfigError``."""
    p = Path(path)
    try:
        text = p.read_bytes().decode("utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read: {exc.strerror or exc}", source=str(p)) from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"not UTF-8 text: {exc.reason}", source=str(p)) from None
    return parse_toml(text, source=str(p))


def load_toml(path: str | os.PathLike[str], cls: type[T]) -> T:
    """Read ``path`` (TOML) into ``cls``; every defect raises ``ConfigError``."""
    return from_mapping(cls, read_toml(path), source=str(Path(path)))


def from_mapping(cls: type[T], data: Mapping[str, Any], *, source: str) -> T:
    """Build dataclass ``cls`` from a parsed TOML mapping; ``source`` names it in errors."""
    try:
        return cast(T, _build(cls, data, ""))
    except _ProblemError as p:
        raise ConfigError(p.problem, source=source, key=p.key) from None


# -- conversion ---------------------------------------------------------------


def _join(prefix: str, name: str) -> str:
    return f"{prefix}.{name}" if prefix else name


def _what(value: Any) -> str:
    """A TOML-flavoured description of a value, for messages."""
    names = {bool: "a boolean", int: "an integer", float: "a float", str: "a string"}
    kind = names.get(type(value))
    if kind is None:
        if isinstance(value, list | tuple):
            return "an array"
        if isinstance(value, Mapping):
            return "a table"
        return f"a {type(value).__name__}"
    text = repr(value)
    return f"{kind} ({text if len(text) <= 40 else text[:37] + '...'})"


def _is_record(tp: Any) -> bool:
    """A class that is read from a TOML table."""
    return isinstance(tp, type) and (
        callable(getattr(tp, "from_dict", None)) or dataclasses.is_dataclass(tp)
    )


_HINTS: dict[type[Any], dict[str, Any]] = {}


def _hints(cls: type[Any]) -> dict[str, Any]:
    hints = _HINTS.get(cls)
    if hints is None:
        try:
            hints = _HINTS[cls] = get_type_hints(cls)
        except NameError as exc:  # a programming error, not a config error
            raise TypeError(f"cannot resolve the type hints of {cls.__qualname__}: {exc}") from exc
    return hints


def _init_fields(cls: type[Any]) -> list[dataclasses.Field[Any]]:
    return [f for f in dataclasses.fields(cls) if f.init]


def _has_default(f: dataclasses.Field[Any]) -> bool:
    return f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING


def kind_of(cls: type[Any]) -> str | None:
    """The ``kind`` tag of a config class: its field's default, else its single Literal."""
    if not dataclasses.is_dataclass(cls):
        return None
    for f in dataclasses.fields(cls):
        if f.name == "kind":
            if isinstance(f.default, str):
                return f.default
            args = get_args(_hints(cls)["kind"])
            if get_origin(_hints(cls)["kind"]) is Literal and len(args) == 1:
                return str(args[0])
    return None


def _build(cls: type[Any], value: Any, key: str) -> Any:
    if not isinstance(value, Mapping):
        raise _ProblemError(key, f"expected a table, got {_what(value)}")
    if not dataclasses.is_dataclass(cls):
        # Not introspectable: the class parses its own table.
        try:
            return cls.from_dict(dict(value))
        except KeyError as exc:
            raise _ProblemError(key, f"missing required key {exc.args[0]!r}") from None
        except (ValueError, TypeError, IndexError) as exc:
            raise _ProblemError(key, str(exc) or type(exc).__name__) from None
    hints = _hints(cls)
    fields = _init_fields(cls)
    names = [f.name for f in fields]
    for k in value:
        if k not in names:
            close = difflib.get_close_matches(str(k), names, n=1)
            hint = f"did you mean {close[0]!r}?" if close else "valid keys: " + ", ".join(names)
            raise _ProblemError(_join(key, str(k)), f"unknown key ({hint})")
    kwargs: dict[str, Any] = {}
    for f in fields:
        fkey = _join(key, f.name)
        if f.name in value:
            kwargs[f.name] = _convert(hints[f.name], value[f.name], fkey)
        elif not _has_default(f):
            raise _ProblemError(fkey, "missing required key")
    try:
        return cls(**kwargs)
    except ValueError as exc:
        raise _blame(cls, key, str(exc)) from None


def _blame(cls: type[Any], key: str, message: str) -> _ProblemError:
    """Point a ``__post_init__`` message at its field when it starts with the field's name."""
    head, _, rest = message.partition(" ")
    head = head.rstrip(":")
    if rest and head in {f.name for f in _init_fields(cls)}:
        return _ProblemError(_join(key, head), rest)
    return _ProblemError(key, message)


def _convert(tp: Any, value: Any, key: str) -> Any:
    origin = get_origin(tp)
    if origin is Literal:
        for choice in get_args(tp):
            if type(choice) is type(value) and choice == value:
                return value
        choices = ", ".join(repr(c) for c in get_args(tp))
        raise _ProblemError(key, f"must be one of {choices}, got {_what(value)}")
    if origin is Union or origin is types.UnionType:
        return _convert_union(get_args(tp), value, key)
    if origin is tuple:
        return _convert_tuple(get_args(tp), value, key)
    if origin is dict:
        kt, vt = get_args(tp)
        if kt is not str:
            raise TypeError(f"{key}: only dict[str, X] is supported, got {tp!r}")
        if not isinstance(value, Mapping):
            raise _ProblemError(key, f"expected a table, got {_what(value)}")
        return {str(k): _convert(vt, v, _join(key, str(k))) for k, v in value.items()}
    if _is_record(tp):
        return _build(tp, value, key)
    if tp is bool:
        if type(value) is not bool:
            raise _ProblemError(key, f"expected true or false, got {_what(value)}")
        return value
    if tp is int:
        if type(value) is not int:
            raise _ProblemError(key, f"expected an integer, got {_what(value)}")
        if not _I64_MIN <= value <= _I64_MAX:
            raise _ProblemError(key, "integer outside the 64-bit range TOML allows")
        return value
    if tp is float:
        if type(value) not in (int, float):
            raise _ProblemError(key, f"expected a number, got {_what(value)}")
        if type(value) is int and not _I64_MIN <= value <= _I64_MAX:
            raise _ProblemError(key, "integer outside the 64-bit range TOML allows")
        if not math.isfinite(value):
            raise _ProblemError(key, f"must be a finite number, got {value}")
        return float(value)
    if tp is str:
        if type(value) is not str:
            raise _ProblemError(key, f"expected a string, got {_what(value)}")
        return value
    raise TypeError(f"{key}: unsupported annotation {tp!r}")


def _convert_union(args: tuple[Any, ...], value: Any, key: str) -> Any:
    alts = [a for a in args if a is not _NONE]
    if _NONE in args and type(value) is str and value == "":
        return None  # TOML has no null: "" spells "none" for every optional key
    records = [a for a in alts if _is_record(a)]
    if records and isinstance(value, Mapping):
        return _build(_pick_kind(records, value, key), value, key)
    errors: list[_ProblemError] = []
    for alt in alts:
        if alt in records:
            continue
        try:
            return _convert(alt, value, key)
        except _ProblemError as p:
            errors.append(p)
    if len(errors) == 1 and not records:
        raise errors[0]
    wanted = list(dict.fromkeys(_type_name(a) for a in alts))
    raise _ProblemError(key, f"expected {' or '.join(wanted)}, got {_what(value)}")


def _pick_kind(records: list[type[Any]], value: Mapping[str, Any], key: str) -> type[Any]:
    if len(records) == 1:
        return records[0]
    kinds: dict[str, type[Any]] = {}
    for cls in records:
        tag = kind_of(cls)
        if tag is None:
            raise TypeError(f"{key}: {cls.__qualname__} in a union needs a 'kind' field")
        kinds[tag] = cls
    valid = ", ".join(repr(k) for k in kinds)
    kkey = _join(key, "kind")
    if "kind" not in value:
        raise _ProblemError(kkey, f"missing required key (one of {valid})")
    tag = value["kind"]
    if type(tag) is not str or tag not in kinds:
        raise _ProblemError(kkey, f"unknown kind {tag!r} (valid kinds: {valid})")
    return kinds[tag]


def _convert_tuple(args: tuple[Any, ...], value: Any, key: str) -> tuple[Any, ...]:
    if not isinstance(value, list | tuple):
        raise _ProblemError(key, f"expected an array, got {_what(value)}")
    if len(args) == 2 and args[1] is Ellipsis:
        return tuple(_convert(args[0], v, f"{key}[{i}]") for i, v in enumerate(value))
    if len(value) != len(args):
        raise _ProblemError(key, f"expected an array of {len(args)} items, got {len(value)}")
    pairs = enumerate(zip(args, value, strict=True))
    return tuple(_convert(t, v, f"{key}[{i}]") for i, (t, v) in pairs)


def _type_name(tp: Any) -> str:
    if get_origin(tp) is Literal:
        return " or ".join(repr(a) for a in get_args(tp))
    if get_origin(tp) is tuple:
        return "an array"
    if _is_record(tp) or get_origin(tp) is dict:
        return "a table"
    names = {bool: "a boolean", int: "an integer", float: "a number", str: "a string"}
    return names.get(tp, repr(tp))


# -- the other way: dataclasses to TOML ----------------------------------------


def to_mapping(obj: Any) -> dict[str, Any]:
    """A dataclass as a TOML-ready mapping, ``from_mapping``'s inverse.

    None (of an ``X | None`` field) is written as ``""``, which the loader reads back as None.
    """
    out = _plain(obj)
    if not isinstance(out, dict):
        raise TypeError(f"expected a dataclass or a mapping, got {type(obj).__name__}")
    return out


def _plain(value: Any) -> Any:
    if callable(getattr(value, "to_toml_dict", None)):
        return dict(value.to_toml_dict())
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        hints = _hints(type(value))
        out: dict[str, Any] = {}
        # "kind" first: it says which of a union's tables the rest belongs to.
        fields = sorted(
            (f for f in dataclasses.fields(value) if f.init), key=lambda f: f.name != "kind"
        )
        for f in fields:
            v = getattr(value, f.name)
            if v is not None:
                out[f.name] = _plain(v)
            elif f.default is None and _records_in(hints[f.name]):
                continue  # an absent section says it better than `key = ""`
            elif _NONE in get_args(hints[f.name]):
                out[f.name] = ""  # the loader's spelling of "none"
        return out
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items() if v is not None}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if hasattr(value, "tolist"):  # numpy arrays and scalars
        return value.tolist()
    return value


def toml_value(value: Any) -> str:
    """One TOML value (scalar, array or inline table) as text."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return _toml_string(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return "{" + ", ".join(f"{_toml_key(k)} = {toml_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(f"no TOML form for {type(value).__name__}")


def _toml_string(s: str) -> str:
    out = ['"']
    for ch in s:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ch < " " or ch == "\x7f":
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    out.append('"')
    return "".join(out)


def _toml_key(k: str) -> str:
    bare = k and all(c.isascii() and (c.isalnum() or c in "-_") for c in k)
    return k if bare else _toml_string(k)


def dumps_toml(data: Mapping[str, Any], *, prefix: str = "") -> str:
    """A mapping as a TOML document: scalars first, then one ``[section]`` per table."""
    lines: list[str] = []
    tables: list[tuple[str, Mapping[str, Any]]] = []
    for k, v in data.items():
        if isinstance(v, Mapping):
            tables.append((_join(prefix, _toml_key(k)), v))
        else:
            lines.append(f"{_toml_key(k)} = {toml_value(v)}")
    for name, table in tables:
        if lines:
            lines.append("")
        lines.append(f"[{name}]")
        body = dumps_toml(table, prefix=name).rstrip("\n")
        if body:
            lines.append(body)
    return "\n".join(lines) + "\n"


# -- introspection for generated documentation ---------------------------------


@dataclass(frozen=True, slots=True)
class KeySpec:
    """One settable key of a config tree, for reference tables."""

    key: str  # dotted, e.g. "glove.port"
    owner: type[Any]  # the dataclass that declares it
    name: str  # the field name
    type_name: str  # TOML-flavoured, e.g. "number", "array of string"
    default: Any  # dataclasses.MISSING when required
    when: str  # e.g. 'glove.kind = "serial"', or "" when the key always applies
    metadata: Mapping[str, Any]


def iter_keys(cls: type[Any], prefix: str = "", when: str = "") -> Iterator[KeySpec]:
    """Every key of ``cls`` and its nested tables; union members are tagged by ``when``."""
    hints = _hints(cls)
    for f in _init_fields(cls):
        key = _join(prefix, f.name)
        tp = hints[f.name]
        records = _records_in(tp)
        default: Any = f.default
        if f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        if records and all(dataclasses.is_dataclass(r) for r in records):
            for r in records:
                tag = kind_of(r) if len(records) > 1 else None
                sub_when = f'{key}.kind = "{tag}"' if tag is not None else when
                yield from iter_keys(r, key, sub_when)
            continue
        yield KeySpec(key, cls, f.name, describe_type(tp), default, when, f.metadata)


def _records_in(tp: Any) -> list[type[Any]]:
    if get_origin(tp) is Union or get_origin(tp) is types.UnionType:
        return [a for a in get_args(tp) if _is_record(a)]
    return [tp] if _is_record(tp) else []


def describe_type(tp: Any) -> str:
    """A TOML-flavoured name of an annotation: ``number``, ``array of string``, ..."""
    origin = get_origin(tp)
    if origin is Literal:
        return " \\| ".join(toml_value(a) for a in get_args(tp))
    if origin is Union or origin is types.UnionType:
        parts = [describe_type(a) for a in get_args(tp) if a is not _NONE]
        text = " or ".join(parts)
        return f"{text} (optional)" if _NONE in get_args(tp) else text
    if origin is tuple:
        args = get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return f"array of {describe_type(args[0])}"
        items = [describe_type(a) for a in args]
        if len(set(items)) == 1:
            return f"array of {len(args)} {items[0]}"
        return f"array ({', '.join(items)})"
    if origin is dict:
        return f"table of {describe_type(get_args(tp)[1])}"
    if _is_record(tp):
        return "table"
    names = {bool: "boolean", int: "integer", float: "number", str: "string"}
    return names.get(tp, repr(tp))


__all__ = [
    "KeySpec",
    "describe_type",
    "dumps_toml",
    "from_mapping",
    "iter_keys",
    "kind_of",
    "load_toml",
    "to_mapping",
    "toml_value",
]
