"""hrc.settings: TOML into typed frozen dataclasses, one ConfigError for every defect."""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Union, get_args, get_origin, get_type_hints

import pytest
from hypothesis import given
from hypothesis import strategies as st

from hrc.errors import ConfigError
from hrc.glove.config import (
    BleLinkConfig,
    GloveEmulatorConfig,
    GloveSourceConfig,
    ReplayConfig,
    SerialLinkConfig,
)
from hrc.mocap.table import TableFrame
from hrc.settings import (
    describe_type,
    dumps_toml,
    from_mapping,
    iter_keys,
    kind_of,
    load_toml,
    to_mapping,
    toml_value,
)


@dataclass(frozen=True, slots=True)
class Point:
    kind: Literal["point"] = "point"
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True, slots=True)
class Circle:
    radius: float
    kind: Literal["circle"] = "circle"

    def __post_init__(self) -> None:
        if not self.radius > 0:
            raise ValueError(f"radius must be positive, got {self.radius}")


@dataclass(frozen=True, slots=True)
class Limits:
    low: float = 0.0
    high: float = 1.0

    def __post_init__(self) -> None:
        if self.high < self.low:
            raise ValueError("the range is empty: high < low")


@dataclass(frozen=True, slots=True)
class Example:
    name: str
    shape: Point | Circle
    count: int = 1
    enabled: bool = True
    mode: Literal["fast", "slow"] = "fast"
    tags: tuple[str, ...] = ()
    path: str | None = None
    timeout_s: float | None = None
    limits: Limits = field(default_factory=Limits)
    weights: dict[str, int] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class Glove:
    glove: GloveSourceConfig
    emulator: GloveEmulatorConfig = field(default_factory=GloveEmulatorConfig)


@dataclass(frozen=True, slots=True)
class WithTable:
    table: TableFrame | None = None


class Parsed:
    """Not a dataclass: parses its own table."""

    def __init__(self, n: int) -> None:
        self.n = n

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Parsed:
        return cls(int(d["n"]))


@dataclass(frozen=True, slots=True)
class WithParsed:
    p: Parsed


def load(cls: type[Any], text: str) -> Any:
    return from_mapping(cls, tomllib.loads(text), source="t.toml")


def error(cls: type[Any], text: str) -> str:
    with pytest.raises(ConfigError) as info:
        load(cls, text)
    return str(info.value)


MINIMAL = 'name = "n"\n[shape]\nkind = "point"\n'


# -- happy paths ----------------------------------------------------------------


def test_defaults_fill_absent_keys() -> None:
    ex = load(Example, MINIMAL)
    assert ex == Example(name="n", shape=Point())


def test_every_supported_type() -> None:
    ex = load(
        Example,
        """
        name = "x"
        count = 3
        enabled = false
        mode = "slow"
        tags = ["a", "b"]
        path = "/tmp/p"
        timeout_s = 2
        weights = { a = 1, b = 2 }
        [shape]
        kind = "circle"
        radius = 5
        [limits]
        low = -1.5
        """,
    )
    assert ex == Example(
        name="x",
        shape=Circle(radius=5.0),
        count=3,
        enabled=False,
        mode="slow",
        tags=("a", "b"),
        path="/tmp/p",
        timeout_s=2.0,
        limits=Limits(low=-1.5),
        weights={"a": 1, "b": 2},
    )
    assert type(ex.timeout_s) is float  # an integer is accepted for a float, as a float
    assert type(ex.shape.radius) is float


def test_fixed_tuple() -> None:
    ex = load(Example, 'name = "n"\n[shape]\nkind = "point"\nxyz = [1, 2.5, -3]\n')
    assert ex.shape.xyz == (1.0, 2.5, -3.0)


def test_empty_string_means_none_for_optional_keys_only() -> None:
    assert load(Example, 'path = ""\n' + MINIMAL).path is None
    assert load(Example, 'timeout_s = ""\n' + MINIMAL).timeout_s is None
    msg = error(Example, 'count = ""\n' + MINIMAL)
    assert msg.startswith("t.toml: count: expected an integer, got a string ('')")


def test_glove_union_by_kind() -> None:
    g = load(Glove, '[glove]\nkind = "serial"\nport = "/dev/ttyX"\nbackoff_max_s = 2\n')
    assert g.glove == SerialLinkConfig(port="/dev/ttyX", backoff_max_s=2.0)
    g = load(Glove, '[glove]\nkind = "replay"\ncapture_path = "a.pcap"\nrealtime = false\n')
    assert g.glove == ReplayConfig(capture_path="a.pcap", realtime=False)
    g = load(
        Glove,
        '[glove]\nkind = "ble"\nservice_uuid = "s"\ncharacteristic_uuid = "c"\nname = "g"\n'
        "[emulator]\nstall_s = [0.1, 0.2]\n",
    )
    assert g.glove == BleLinkConfig(service_uuid="s", characteristic_uuid="c", name="g")
    assert g.emulator.stall_s == (0.1, 0.2)


def test_table_frame_is_introspected() -> None:
    text = "[table]\norigin_mm = [1, 2, 3]\nrotation = [[0, 1, 0], [-1, 0, 0], [0, 0, 1]]\n"
    t = load(WithTable, text).table
    assert t == TableFrame((1.0, 2.0, 3.0), ((0.0, 1.0, 0.0), (-1.0, 0.0, 0.0), (0.0, 0.0, 1.0)))
    assert load(WithTable, "").table is None


def test_from_dict_class() -> None:
    assert load(WithParsed, "[p]\nn = 4\n").p.n == 4
    assert error(WithParsed, "[p]\nm = 4\n") == "t.toml: p: missing required key 'n'"


def test_load_toml_reads_a_file(tmp_path: Path) -> None:
    p = tmp_path / "c.toml"
    p.write_text(MINIMAL, encoding="utf-8")
    assert load_toml(p, Example).name == "n"
    assert load_toml(str(p), Example).name == "n"


# -- errors ---------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ('name = "n"\n', "t.toml: shape: missing required key"),
        ("[shape]\nkind = 'point'\n", "t.toml: name: missing required key"),
        (MINIMAL + "colour = 1\n", "t.toml: shape.colour: unknown key (valid keys: kind, xyz)"),
        ('nme = "x"\n' + MINIMAL, "t.toml: nme: unknown key (did you mean 'name'?)"),
        (
            'name = "n"\n[shape]\n',
            "t.toml: shape.kind: missing required key (one of 'point', 'circle')",
        ),
        (
            'name = "n"\n[shape]\nkind = "square"\n',
            "t.toml: shape.kind: unknown kind 'square' (valid kinds: 'point', 'circle')",
        ),
        ('name = "n"\nshape = 3\n', "t.toml: shape: expected a table, got an integer (3)"),
        (
            "name = 1\n[shape]\nkind='point'\n",
            "t.toml: name: expected a string, got an integer (1)",
        ),
        ("count = 1.0\n" + MINIMAL, "t.toml: count: expected an integer, got a float (1.0)"),
        ("count = true\n" + MINIMAL, "t.toml: count: expected an integer, got a boolean (True)"),
        (
            "timeout_s = true\n" + MINIMAL,
            "t.toml: timeout_s: expected a number, got a boolean (True)",
        ),
        ("timeout_s = nan\n" + MINIMAL, "t.toml: timeout_s: must be a finite number, got nan"),
        ("timeout_s = inf\n" + MINIMAL, "t.toml: timeout_s: must be a finite number, got inf"),
        ("enabled = 1\n" + MINIMAL, "t.toml: enabled: expected true or false, got an integer (1)"),
        (
            "mode = 'Fast'\n" + MINIMAL,
            "t.toml: mode: must be one of 'fast', 'slow', got a string ('Fast')",
        ),
        ("tags = 'a'\n" + MINIMAL, "t.toml: tags: expected an array, got a string ('a')"),
        ("tags = ['a', 2]\n" + MINIMAL, "t.toml: tags[1]: expected a string, got an integer (2)"),
        (
            "weights = {a = 'x'}\n" + MINIMAL,
            "t.toml: weights.a: expected an integer, got a string ('x')",
        ),
        (
            'name = "n"\n[shape]\nkind = "point"\nxyz = [1, 2]\n',
            "t.toml: shape.xyz: expected an array of 3 items, got 2",
        ),
        (
            'name = "n"\n[shape]\nkind = "circle"\nradius = -1\n',
            "t.toml: shape.radius: must be positive, got -1.0",
        ),
        (MINIMAL + "[limits]\nhigh = -1\n", "t.toml: limits: the range is empty: high < low"),
        (
            "count = 9223372036854775808\n" + MINIMAL,
            "t.toml: count: integer outside the 64-bit range TOML allows",
        ),
        (
            "when = 1979-05-27\n" + MINIMAL,
            "t.toml: when: unknown key (valid keys: name, shape, count,",
        ),
    ],
)
def test_errors_name_file_and_dotted_key(text: str, expected: str) -> None:
    assert error(Example, text).startswith(expected)


def test_post_init_error_points_at_its_field() -> None:
    msg = error(Glove, '[glove]\nkind = "replay"\ncapture_path = "a"\nspeed = 0\n')
    assert msg == "t.toml: glove.speed: must be a positive finite number, got 0.0"
    msg = error(Glove, '[glove]\nkind = "serial"\nport = "p"\nbackoff_max_s = 0.01\n')
    assert msg.startswith("t.toml: glove: backoff needs 0 < initial <= max")


def test_table_frame_checks_become_config_errors() -> None:
    msg = error(
        WithTable, "[table]\norigin_mm = [0, 0, 0]\nrotation = [[1, 0, 0], [0, 1, 0], [0, 0, 2]]\n"
    )
    assert msg == "t.toml: table.rotation: is not orthonormal"
    msg = error(
        WithTable, "[table]\norigin_mm = [0, 0]\nrotation = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\n"
    )
    assert msg == "t.toml: table.origin_mm: expected an array of 3 items, got 2"


def test_file_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"missing\.toml: cannot read"):
        load_toml(tmp_path / "missing.toml", Example)
    bad = tmp_path / "bad.toml"
    bad.write_text("name = \n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"bad\.toml: not valid TOML"):
        load_toml(bad, Example)
    binary = tmp_path / "bin.toml"
    binary.write_bytes(b'name = "\xff"\n')
    with pytest.raises(ConfigError, match=r"bin\.toml: not UTF-8"):
        load_toml(binary, Example)


def test_config_error_fields() -> None:
    with pytest.raises(ConfigError) as info:
        load(Example, "count = 'x'\n" + MINIMAL)
    assert (info.value.source, info.value.key) == ("t.toml", "count")
    assert info.value.problem.startswith("expected an integer")


def test_unsupported_annotation_is_a_programming_error() -> None:
    @dataclass(frozen=True)
    class Bad:
        x: set[int] = field(default_factory=set)

    with pytest.raises(TypeError):
        from_mapping(Bad, {"x": [1]}, source="t")


# -- writing --------------------------------------------------------------------


def test_to_mapping_round_trips_through_toml() -> None:
    ex = Example(
        name='quote " and \\ and \n newline',
        shape=Circle(2.5),
        tags=("a",),
        path=None,
        timeout_s=None,
        weights={"odd key": 3},
    )
    text = dumps_toml(to_mapping(ex))
    assert 'path = ""' in text
    assert 'timeout_s = ""' in text
    assert load(Example, text) == ex
    g = Glove(SerialLinkConfig(port="/dev/x", give_up_after_s=3.0))
    assert load(Glove, dumps_toml(to_mapping(g))) == g
    t = WithTable(TableFrame.identity())
    assert load(WithTable, dumps_toml(to_mapping(t))) == t


@given(st.text(max_size=30))
def test_toml_strings_round_trip(s: str) -> None:
    assert tomllib.loads(f"k = {toml_value(s)}")["k"] == s


@given(st.floats(allow_nan=False) | st.integers(-(2**63), 2**63 - 1))
def test_toml_numbers_round_trip(x: float) -> None:
    assert tomllib.loads(f"k = {toml_value(x)}")["k"] == x


# -- introspection --------------------------------------------------------------


def test_iter_keys_and_kinds() -> None:
    keys = {(k.key, k.when): k for k in iter_keys(Example)}
    assert keys[("shape.radius", 'shape.kind = "circle"')].type_name == "number"
    assert keys[("shape.xyz", 'shape.kind = "point"')].type_name == "array of 3 number"
    assert keys[("limits.low", "")].default == 0.0
    assert keys[("name", "")].default is dataclasses.MISSING
    assert keys[("path", "")].type_name == "string (optional)"
    assert describe_type(Literal["a", "b"]) == '"a" \\| "b"'
    assert kind_of(Circle) == "circle"
    assert kind_of(Limits) is None


# -- property: arbitrary input raises ConfigError and nothing else ---------------

KINDS = ["point", "circle", "serial", "ble", "replay", "sim", "vicon", "none"]
SCALARS = st.one_of(
    st.booleans(),
    st.integers(-(2**70), 2**70),
    st.floats(),
    st.text(max_size=6),
    st.sampled_from(KINDS),
    st.dates(),
)
JUNK = st.recursive(
    SCALARS,
    lambda ch: st.lists(ch, max_size=4) | st.dictionaries(st.text(max_size=5), ch, max_size=4),
    max_leaves=12,
)


def for_hint(tp: Any, depth: int = 0) -> st.SearchStrategy[Any]:
    """Mostly well-typed values for ``tp``, with junk mixed in at every level."""
    origin = get_origin(tp)
    if origin is Literal:
        typed: st.SearchStrategy[Any] = st.sampled_from(get_args(tp))
    elif origin is Union or origin is types.UnionType:
        alts = [for_hint(a, depth + 1) for a in get_args(tp) if a is not type(None)]
        typed = st.one_of([*alts, st.just("")] if type(None) in get_args(tp) else alts)
    elif origin is tuple:
        args = get_args(tp)
        inner = for_hint(args[0], depth + 1)
        typed = (
            st.lists(inner, max_size=4)
            if args[-1] is Ellipsis
            else st.lists(inner, min_size=2, max_size=4)
        )
    elif origin is dict:
        typed = st.dictionaries(
            st.text(max_size=4), for_hint(get_args(tp)[1], depth + 1), max_size=3
        )
    elif dataclasses.is_dataclass(tp) and depth < 6:
        hints = get_type_hints(tp)
        fields = [f for f in dataclasses.fields(tp) if f.init]
        # "kind" always: it picks the member of a union.
        need = {f.name for f in fields if not has_default(f) or f.name == "kind"}
        required = {f.name: for_hint(hints[f.name], depth + 1) for f in fields if f.name in need}
        optional = {
            f.name: for_hint(hints[f.name], depth + 1) for f in fields if f.name not in need
        }
        typed = st.fixed_dictionaries(required, optional=optional)
    elif tp is float:
        typed = st.floats(-10, 100) | st.floats() | st.integers(-(2**66), 2**66)
    elif tp is int:
        typed = st.integers(-(2**66), 2**66)
    elif tp is str:
        typed = st.text(max_size=8)
    elif tp is bool:
        typed = st.booleans()
    else:
        typed = JUNK
    # Mostly typed, so that deep keys and __post_init__ checks are reached too.
    return st.sampled_from(range(12)).flatmap(lambda i: JUNK if i == 11 else typed)


def has_default(f: dataclasses.Field[Any]) -> bool:
    return f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING


@pytest.mark.parametrize("cls", [Example, Glove, WithTable, GloveEmulatorConfig])
@given(data=st.data())
def test_arbitrary_input_raises_only_config_error(cls: type[Any], data: st.DataObject) -> None:
    raw = data.draw(st.one_of(for_hint(cls), st.dictionaries(st.text(max_size=5), JUNK)))
    if not isinstance(raw, dict):
        raw = {"value": raw}
    try:
        obj = from_mapping(cls, raw, source="h.toml")
    except ConfigError as exc:
        message = str(exc)
        assert message.startswith("h.toml: ")
        return
    # Whatever loads also survives writing it out and reading it back.
    again = from_mapping(cls, tomllib.loads(dumps_toml(to_mapping(obj))), source="again")
    assert again == obj


def test_finite_check_covers_every_float() -> None:
    # NaN would slip past "x > 0"-style checks in __post_init__; the loader stops it first.
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(ConfigError, match="finite"):
            from_mapping(Limits, {"low": bad}, source="t")
