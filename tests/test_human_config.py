"""hrc.human.config: the shipped configs, impossible values, paths, describe, dump_table, docs."""

from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from test_settings import for_hint

from hrc.errors import ConfigError
from hrc.glove.config import ReplayConfig, SerialLinkConfig
from hrc.human.config import (
    CaptureConfig,
    HumanConfig,
    NetworkConfig,
    SimGloveConfig,
    describe,
    dump_table,
    load_human_config,
    main,
    reference_markdown,
)
from hrc.mocap.config import ReplayMocapConfig, SimMocapConfig, ViconMocapConfig
from hrc.mocap.table import TableFrame
from hrc.settings import dumps_toml, from_mapping, iter_keys

ROOT = Path(__file__).resolve().parents[1]
HUMAN = ROOT / "daemons" / "human.toml"
HUMAN_SIM = ROOT / "daemons" / "human-sim.toml"
DOC = ROOT / "docs" / "configuration-human.md"

BASE = '[glove]\nkind = "sim"\n[mocap]\nkind = "sim"\n'


def write(tmp_path: Path, text: str, name: str = "h.toml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def load_error(tmp_path: Path, text: str) -> str:
    p = write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_human_config(p)
    message = str(info.value)
    assert message.startswith(f"{p}: ")
    return message[len(f"{p}: ") :]


def flat_keys(d: dict[str, Any], prefix: str = "") -> set[str]:
    out: set[str] = set()
    for k, v in d.items():
        key = f"{prefix}.{k}" if prefix else k
        out |= flat_keys(v, key) if isinstance(v, dict) else {key}
    return out


def expected_keys(config: HumanConfig) -> set[str]:
    """Every key of the configured kinds (the table section is optional)."""
    active = {f'glove.kind = "{config.glove.kind}"', f'mocap.kind = "{config.mocap.kind}"', ""}
    return {
        k.key for k in iter_keys(HumanConfig) if k.when in active and not k.key.startswith("table.")
    }


# -- the shipped files ------------------------------------------------------------


def test_shipped_default_is_safe_and_local() -> None:
    cfg = load_human_config(HUMAN)
    assert cfg.network == NetworkConfig()
    assert cfg.network.bind_host == "127.0.0.1"
    assert cfg.network.allow == ("127.0.0.1/32",)
    assert cfg.glove == SerialLinkConfig(port="/dev/hrc-glove")
    assert cfg.mocap == ViconMocapConfig()
    assert cfg.table is None
    assert cfg.capture.path is None


def test_shipped_sim_config() -> None:
    cfg = load_human_config(HUMAN_SIM)
    assert cfg.glove == SimGloveConfig()
    assert cfg.mocap == SimMocapConfig()


@pytest.mark.parametrize("path", [HUMAN, HUMAN_SIM])
def test_shipped_files_list_every_key(path: Path) -> None:
    cfg = load_human_config(path)
    present = flat_keys(tomllib.loads(path.read_text(encoding="utf-8")))
    assert present == expected_keys(cfg)


def uncomment_block(text: str, first: str) -> str:
    """The commented lines from ``# {first}`` to the next blank comment line, uncommented."""
    lines = text.splitlines()
    start = lines.index(f"# {first}")
    block = []
    for line in lines[start:]:
        if not line.startswith("# ") or line.strip() == "#":
            break
        block.append(line[2:])
    return "\n".join(block) + "\n"


@pytest.mark.parametrize(("section", "cls"), [("glove", SimGloveConfig), ("mocap", SimMocapConfig)])
def test_commented_alternatives_in_the_default_load(
    tmp_path: Path, section: str, cls: type[Any]
) -> None:
    text = HUMAN.read_text(encoding="utf-8")
    block = uncomment_block(text.split(f"\n[{section}]\n", 1)[1], 'kind = "sim"')
    other = "mocap" if section == "glove" else "glove"
    cfg = load_human_config(write(tmp_path, f"[{section}]\n{block}[{other}]\nkind = 'sim'\n"))
    assert getattr(cfg, section) == cls()
    assert {k.split(" ")[0] for k in block.splitlines()} == {
        k.name for k in iter_keys(HumanConfig) if k.when == f'{section}.kind = "sim"'
    }


def test_table_example_in_the_default_loads(tmp_path: Path) -> None:
    text = HUMAN.read_text(encoding="utf-8")
    block = uncomment_block(text, "[table]")
    cfg = load_human_config(write(tmp_path, BASE + block))
    assert cfg.table == TableFrame.identity()


# -- impossible values are rejected at load, naming the key -------------------------


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("[network]\nbind_port = 0\n", "network.bind_port: must be in 1..65535, got 0"),
        ("[network]\nbind_port = 65536\n", "network.bind_port: must be in 1..65535"),
        ("[network]\nbind_host = 'localhost'\n", "network.bind_host: must be an IP address"),
        ("[network]\nallow = []\n", "network.allow: must list at least one"),
        ("[network]\nallow = ['10.0.0.1/8']\n", "network.allow: entry '10.0.0.1/8' is not an IP"),
        ("[network]\nallow = ['example.org']\n", "network.allow: entry 'example.org' is not"),
        ("[network]\nallow = ['::1']\n", "network.allow: has no IPv4 network"),
        ("[network]\nlease_s = 0\n", "network.lease_s: must be in (0, 60] seconds, got 0.0"),
        ("[network]\nlease_s = 61\n", "network.lease_s: must be in (0, 60]"),
        ("[network]\nmax_subscribers = 0\n", "network.max_subscribers: must be in 1..256"),
        ("[network]\nmax_subscribers = 1000\n", "network.max_subscribers: must be in 1..256"),
        ("mocap_stale_ms = 0\n", "mocap_stale_ms: must be in (0, 10000] milliseconds"),
        ("mocap_stale_ms = -5\n", "mocap_stale_ms: must be in (0, 10000]"),
        ("mocap_stale_ms = nan\n", "mocap_stale_ms: must be a finite number, got nan"),
        ("[status]\ninterval_s = 0\n", "status.interval_s: must be in [0.05, 3600] seconds"),
        ("[occlusion]\nwindow_s = 0\n", "occlusion.window_s: must be a positive finite number"),
        ("[network]\nport = 1\n", "network.port: unknown key (did you mean 'bind_port'?)"),
    ],
)
def test_impossible_values(tmp_path: Path, text: str, expected: str) -> None:
    # Top-level keys must precede the sections of BASE.
    top = "" if text.startswith("[") else text
    body = BASE + (text if text.startswith("[") else "")
    assert load_error(tmp_path, top + body).startswith(expected)


@pytest.mark.parametrize(
    ("glove", "expected"),
    [
        ("kind = 'sim'\nbyte_loss = 2\n", "glove.byte_loss: must be a probability in [0, 1]"),
        ("kind = 'sim'\nbit_flip = -0.1\n", "glove.bit_flip: must be a probability"),
        ("kind = 'sim'\nperiod_s = 0.001\n", "glove.period_s: must be in [0.002, 1] seconds"),
        ("kind = 'sim'\nstall_rate_hz = -1\n", "glove.stall_rate_hz: must be in [0, 1000]"),
        ("kind = 'serial'\nport = 'p'\nbaudrate = 0\n", "glove.baudrate: must be positive"),
        ("kind = 'serial'\n", "glove.port: missing required key"),
        (
            "kind = 'usb'\n",
            "glove.kind: unknown kind 'usb' (valid kinds: 'serial', 'ble', 'replay', 'sim')",
        ),
        ("kind = 'replay'\ncapture_path = 'nope.pcap'\n", "glove.capture_path: "),
    ],
)
def test_impossible_glove_values(tmp_path: Path, glove: str, expected: str) -> None:
    assert load_error(tmp_path, f"[glove]\n{glove}[mocap]\nkind = 'none'\n").startswith(expected)


def test_vicon_without_table_markers_needs_a_table(tmp_path: Path) -> None:
    text = "[glove]\nkind = 'sim'\n[mocap]\nkind = 'vicon'\ntable_subject = ''\n"
    assert load_error(tmp_path, text).startswith("table: is required when mocap.table_subject")
    table = "[table]\norigin_mm = [0, 0, 0]\nrotation = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\n"
    assert load_human_config(write(tmp_path, text + table)).table == TableFrame.identity()


def test_sections_are_required_where_they_have_no_default(tmp_path: Path) -> None:
    assert load_error(tmp_path, "[glove]\nkind = 'sim'\n") == "mocap: missing required key"
    assert load_error(tmp_path, "") == "glove: missing required key"


# -- paths ---------------------------------------------------------------------


def test_replay_captures_must_exist_and_resolve_next_to_the_config(tmp_path: Path) -> None:
    (tmp_path / "caps").mkdir()
    cap = tmp_path / "caps" / "s.pcapng"
    cap.write_bytes(b"")
    text = (
        "[glove]\nkind = 'replay'\ncapture_path = 'caps/s.pcapng'\n"
        "[mocap]\nkind = 'replay'\ncapture_path = 'caps/s.pcapng'\n"
    )
    cfg = load_human_config(write(tmp_path, text))
    assert isinstance(cfg.glove, ReplayConfig)
    assert isinstance(cfg.mocap, ReplayMocapConfig)
    assert cfg.glove.capture_path == str(cap) == cfg.mocap.capture_path
    missing = text.replace(
        "[mocap]\nkind = 'replay'\ncapture_path = 'caps/s.pcapng'",
        "[mocap]\nkind = 'replay'\ncapture_path = 'caps/x.pcapng'",
    )
    assert (
        load_error(tmp_path, missing)
        == f"mocap.capture_path: {tmp_path / 'caps' / 'x.pcapng'} does not exist"
    )
    a_dir = text.replace("caps/s.pcapng", "caps", 1)
    assert load_error(tmp_path, a_dir) == f"glove.capture_path: {tmp_path / 'caps'} is not a file"


def test_capture_outputs_need_their_directory(tmp_path: Path) -> None:
    cfg = load_human_config(write(tmp_path, BASE + "[capture]\npath = 'session.pcapng'\n"))
    assert cfg.capture == CaptureConfig(path=str(tmp_path / "session.pcapng"))
    msg = load_error(tmp_path, BASE + "[capture]\npath = 'no/such/dir/s.pcapng'\n")
    assert msg == f"capture.path: directory {tmp_path / 'no/such/dir'} does not exist"
    msg = load_error(tmp_path, BASE + f"[capture]\npath = '{tmp_path}'\n")
    assert msg == f"capture.path: {tmp_path} is a directory, not a file to write"
    serial = "[glove]\nkind = 'serial'\nport = '/dev/x'\ncapture_path = 'missing/g.pcap'\n"
    msg = load_error(tmp_path, serial + "[mocap]\nkind = 'none'\n")
    assert msg.startswith("glove.capture_path: directory ")
    assert load_human_config(write(tmp_path, BASE + "[capture]\npath = ''\n")).capture.path is None


def test_home_is_expanded(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("HOME", str(tmp_path))
    cfg = load_human_config(write(tmp_path, BASE + "[capture]\npath = '~/s.pcapng'\n"))
    assert cfg.capture.path == str(tmp_path / "s.pcapng")


# -- describe --------------------------------------------------------------------


@pytest.mark.parametrize("path", [HUMAN, HUMAN_SIM])
def test_describe_reloads_to_the_same_config(tmp_path: Path, path: Path) -> None:
    cfg = load_human_config(path)
    text = describe(cfg)
    assert "[table]: not set" in text
    assert load_human_config(write(tmp_path, text)) == cfg


def test_describe_with_every_optional_set(tmp_path: Path) -> None:
    text = (
        "[glove]\nkind = 'serial'\nport = '/dev/x'\ngive_up_after_s = 5\n"
        "[mocap]\nkind = 'sim'\n[occlusion]\ndamping_s = ''\n"
        "[table]\norigin_mm = [1, 2, 3]\nrotation = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]\n"
    )
    cfg = load_human_config(write(tmp_path, text))
    assert cfg.occlusion.damping_s is None
    again = load_human_config(write(tmp_path, describe(cfg), "again.toml"))
    assert again == cfg


# -- dump_table --------------------------------------------------------------------

TABLE = TableFrame.from_arrays([10.5, -3.0, 700.25], [[0, -1, 0], [1, 0, 0], [0, 0, 1]])


def test_dump_table_appends_to_the_shipped_file_and_keeps_it(tmp_path: Path) -> None:
    original = HUMAN.read_text(encoding="utf-8")
    p = write(tmp_path, original)
    dump_table(p, TABLE)
    new = p.read_text(encoding="utf-8")
    assert new.startswith(original)  # every line and comment kept
    cfg = load_human_config(p)
    assert cfg.table == TABLE
    assert cfg.glove == load_human_config(HUMAN).glove
    # Calibrating again replaces the section instead of adding one.
    dump_table(p, TableFrame.identity())
    again = p.read_text(encoding="utf-8")
    assert again.count("\n[table]") == 1
    assert again.startswith(original)
    assert load_human_config(p).table == TableFrame.identity()


def test_dump_table_replaces_in_place(tmp_path: Path) -> None:
    before = (
        "# top comment\n"
        "[glove]\nkind = 'sim'  # inline comment\n\n"
        "# about the table\n"
        "[table]  # calibrated last week\n"
        "origin_mm = [0, 0, 0]\n"
        "rotation = [\n  [1, 0, 0],\n  [0, 1, 0],\n  [0, 0, 1],\n]\n"
        "\n# about mocap\n"
        "[mocap]\nkind = 'sim'\n"
        "notes = '''\n[not a header]\n'''\n"
    )
    p = write(tmp_path, before.replace("notes = '''\n[not a header]\n'''\n", ""))
    dump_table(p, TABLE)
    text = p.read_text(encoding="utf-8")
    head, tail = text.split("[table]", 1)
    assert head == "# top comment\n[glove]\nkind = 'sim'  # inline comment\n\n# about the table\n"
    assert tail.endswith("\n# about mocap\n[mocap]\nkind = 'sim'\n")
    assert load_human_config(p).table == TABLE


def test_dump_table_ignores_header_lookalikes_inside_values(tmp_path: Path) -> None:
    text = (
        "[glove]\nkind = 'sim'\n"
        "[mocap]\nkind = 'vicon'\nmarkers = [\n'a',\n'b',\n'c',\n'd',\n'e',\n]\n"
        'subject = """\n[table]\n"""\n'
        "[table]\norigin_mm = [0, 0, 0]\nrotation = [\n[1, 0, 0],\n[0, 1, 0],\n[0, 0, 1]\n]\n"
        "[status]\ninterval_s = 2.0\n"
    )
    p = write(tmp_path, text)
    dump_table(p, TABLE)
    cfg = load_human_config(p)
    assert cfg.table == TABLE
    assert cfg.mocap == ViconMocapConfig(markers=("a", "b", "c", "d", "e"), subject="[table]\n")
    assert cfg.status.interval_s == 2.0


def test_dump_table_keeps_crlf(tmp_path: Path) -> None:
    p = tmp_path / "crlf.toml"
    p.write_bytes(BASE.replace("\n", "\r\n").encode())
    dump_table(p, TABLE)
    data = p.read_bytes()
    assert b"\n" not in data.replace(b"\r\n", b"")
    assert load_human_config(p).table == TABLE


@pytest.mark.parametrize(
    "text",
    [
        "table.origin_mm = [0, 0, 0]\n" + BASE,
        "table = { origin_mm = [0, 0, 0] }\n" + BASE,
        BASE + "[table\n",
    ],
)
def test_dump_table_refuses_what_it_cannot_rewrite(tmp_path: Path, text: str) -> None:
    p = write(tmp_path, text)
    with pytest.raises(ConfigError, match=re.escape(str(p))):
        dump_table(p, TABLE)
    assert p.read_text(encoding="utf-8") == text  # untouched


def test_dump_table_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        dump_table(tmp_path / "none.toml", TABLE)


def rotation(q: tuple[float, float, float, float]) -> list[list[float]]:
    w, x, y, z = q
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    return [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]


@settings(max_examples=40, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    q=st.tuples(*[st.floats(-1, 1)] * 4).filter(lambda q: sum(v * v for v in q) > 0.01),
    origin=st.tuples(*[st.floats(-1e4, 1e4)] * 3),
)
def test_dump_table_round_trips_any_table(
    tmp_path: Path, q: tuple[float, float, float, float], origin: tuple[float, float, float]
) -> None:
    table = TableFrame.from_arrays(origin, rotation(q))
    p = write(tmp_path, HUMAN_SIM.read_text(encoding="utf-8"))
    dump_table(p, table)
    dump_table(p, table)
    assert load_human_config(p).table == table


# -- arbitrary input ----------------------------------------------------------------


@given(raw=for_hint(HumanConfig))
def test_arbitrary_human_config_raises_only_config_error(raw: Any) -> None:
    if not isinstance(raw, dict):
        raw = {"value": raw}
    try:
        from_mapping(HumanConfig, raw, source="h.toml")
    except ConfigError as exc:
        message = str(exc)
        assert message.startswith("h.toml: ")


# -- the reference ----------------------------------------------------------------


def test_reference_doc_is_in_sync() -> None:
    expected = reference_markdown()
    assert "(undocumented)" not in expected
    assert DOC.read_text(encoding="utf-8") == expected, (
        "docs/configuration-human.md is stale: run"
        " `python -m hrc.human.config --markdown > docs/configuration-human.md`"
    )


def test_main(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out: list[str] = []
    assert main(["--markdown"], out.append) == 0
    assert out == [reference_markdown()]
    out.clear()
    assert main(["--check", str(HUMAN_SIM)], out.append) == 0
    assert out[0].startswith("# effective hrc-human configuration")
    bad = write(tmp_path, "[glove]\nkind = 'x'\n")
    assert main(["--check", str(bad)], out.append) == 1
    assert "glove.kind: unknown kind 'x'" in capsys.readouterr().err


@settings(max_examples=60, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(raw=for_hint(HumanConfig))
# Found by this property on CI: Path.expanduser raised RuntimeError for ~0.
@example(raw={"glove": {"capture_path": "~0", "kind": "replay"}, "mocap": {"kind": "sim"}})
@example(raw={"capture": {"path": "~no-such-user-hrc/session.pcapng"}})
def test_arbitrary_config_files_raise_only_config_error(tmp_path: Path, raw: Any) -> None:
    if not isinstance(raw, dict):
        raw = {"value": raw}
    try:
        text = dumps_toml(raw)
    except TypeError:
        return  # a value TOML has no text for (a date inside an inline table, ...)
    p = write(tmp_path, text)
    try:
        load_human_config(p)
    except ConfigError as exc:
        message = str(exc)
        assert message.startswith(f"{p}: ")
