"""The parsers behind check-config's report: problem lines, fixes, zenoh endpoints,
and the loader that reports every bad key (hypothesis)."""

from __future__ import annotations

import string
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hrc.errors import ConfigError
from hrc.ops.config_load import MAX_PROBLEMS, load_collecting, prune
from hrc.ops.problems import ConfigProblemsError, Problem, from_error, split_fix
from hrc.ops.startup_checks import local_address_error, split_endpoint
from hrc.robot.config import RobotConfig
from hrc.settings import dumps_toml, load_toml

REF = "docs/configuration-robot.md"


@given(st.text(), st.text(), st.text(), st.text())
def test_a_problem_is_always_one_line(file: str, key: str, message: str, fix: str) -> None:
    line = Problem(file, key, message, fix).line()
    assert "\n" not in line and "\r" not in line


def test_problem_line_format() -> None:
    p = Problem("/etc/hrc/robot.toml", "security.key_file", "missing", "keygen")
    assert p.line() == "/etc/hrc/robot.toml: [security] key_file: missing (fix: keygen)"
    assert Problem("f.toml", "mocap_stale_ms", "bad").line() == "f.toml: mocap_stale_ms: bad"
    assert Problem("f.toml", "", "not valid TOML").line() == "f.toml: not valid TOML"


def test_fixes_written_into_messages_are_shown_once() -> None:
    assert split_fix("mode 0644; fix: chmod 600 /k") == ("mode 0644", "chmod 600 /k")
    assert split_fix("does not exist (make one with: hrc-robot keygen -o /k)") == (
        "does not exist",
        "hrc-robot keygen -o /k",
    )
    assert split_fix("plain (a remark)") == ("plain (a remark)", "")
    err = ConfigError("the key file is loose; fix: chmod 600 /k", source="/k")
    p = from_error(err, "robot.toml", "security.key_file")
    assert (p.message, p.fix) == ("/k: the key file is loose", "chmod 600 /k")


def test_the_error_carries_exit_78_and_a_summary() -> None:
    exc = ConfigProblemsError([Problem("f", "a.b", "x"), Problem("f", "c", "y")], "f", "run")
    assert exc.exit_code == 78
    assert str(exc) == "run: f: 2 configuration problems"
    assert isinstance(exc, ConfigError)


_HOSTS = st.one_of(
    st.ip_addresses(v=4).map(str),
    st.ip_addresses(v=6).map(lambda a: f"[{a}]"),
    st.text(string.ascii_lowercase + string.digits + "-.", min_size=1, max_size=30),
)


@given(
    st.sampled_from(["tcp", "udp", "tls", "quic", "ws"]),
    _HOSTS,
    st.integers(1, 65535),
    st.sampled_from(["", "#iface=eth0", "?prio=1"]),
)
def test_split_endpoint_round_trips(proto: str, host: str, port: int, tail: str) -> None:
    got = split_endpoint(f"{proto}/{host}:{port}{tail}")
    assert got == (host.removeprefix("[").removesuffix("]"), port)


@given(st.text(max_size=60))
def test_split_endpoint_rejects_with_value_error_only(text: str) -> None:
    try:
        got = split_endpoint(text)
    except ValueError:
        return
    assert got is None or (isinstance(got[0], str) and 1 <= got[1] <= 65535)


@pytest.mark.parametrize("bad", ["tcp/127.0.0.1", "tcp/127.0.0.1:0", "tcp/:7447", "tcp/h:99999"])
def test_split_endpoint_names_the_problem(bad: str) -> None:
    with pytest.raises(ValueError, match="PROTO/HOST:PORT"):
        split_endpoint(bad)


def test_loopback_and_wildcards_are_local_and_test_net_is_not() -> None:
    assert local_address_error("127.0.0.1") == ""
    assert local_address_error("0.0.0.0") == ""
    assert "not an address of this host" in local_address_error("192.0.2.1")


def test_prune_takes_out_leaves_only() -> None:
    data = {"a": {"b": 1, "t": {"x": 2}}, "arr": [{"id": 1}], "xs": [1, 2]}
    assert prune(data, "a.b")
    assert "b" not in data["a"]
    assert not prune(data, "a.t")  # a whole table: its own keys are unknown
    assert not prune(data, "arr")  # an array of tables
    assert prune(data, "xs[1]")
    assert data["xs"] == [1]
    assert not prune(data, "a.missing")
    assert not prune(data, "a.b.c")


# -- the loader: every bad key, never a crash --------------------------------------

_VALUES = st.one_of(
    st.integers(-(2**63), 2**63 - 1),
    st.floats(allow_nan=False, allow_infinity=False),
    st.booleans(),
    st.text(max_size=8),
    st.lists(st.integers(0, 70000), max_size=3),
)
_SECTIONS = {
    "network": ["bind_host", "bind_port", "human_port", "lease_ms", "stale_ms", "bind_prot"],
    "intent": ["model", "threshold", "min_time_s", "decoder", "commit_prob", "speed"],
    "servo": ["period_ms", "realtime", "period"],
    "security": ["insecure", "replay_window", "key"],
    "explain": ["log", "send_to"],
}
_CONFIGS = st.fixed_dictionaries(
    {},
    optional={
        sec: st.dictionaries(st.sampled_from(keys), _VALUES, max_size=4)
        for sec, keys in _SECTIONS.items()
    },
)


@settings(max_examples=60, deadline=None)
@given(_CONFIGS)
def test_load_collecting_reports_the_loaders_first_error_and_never_crashes(
    tmp_path_factory: pytest.TempPathFactory, data: dict[str, dict[str, object]]
) -> None:
    path = tmp_path_factory.mktemp("cfg") / "robot.toml"
    path.write_text(dumps_toml(data), encoding="utf-8")
    cfg, problems = load_collecting(str(path), RobotConfig, reference=REF)
    first: ConfigError | None = None
    try:
        expected = load_toml(path, RobotConfig)
    except ConfigError as exc:
        first = exc
    if first is None:
        assert problems == [] and cfg == expected
    else:
        assert problems, "the loader refused it, so must the collector"
        assert (problems[0].key, problems[0].file) == (first.key, str(path))
        assert first.problem in problems[0].message
    keys = [p.key for p in problems]
    assert len(keys) == len(set(keys)) <= MAX_PROBLEMS  # no defect reported twice
    assert all(p.fix for p in problems)


def test_load_collecting_finds_each_bad_key(tmp_path: Path) -> None:
    path = tmp_path / "robot.toml"
    path.write_text(
        '[intent]\nmodel = "bundled:intent.onnx"\nthreshold = 2.0\nspeed = 1\n'
        '[network]\nbind_port = -1\nhuman_port = "x"\n[servo]\nperiod_ms = 0.1\n'
    )
    cfg, problems = load_collecting(str(path), RobotConfig, reference=REF)
    assert sorted(p.key for p in problems) == [
        "intent.speed",
        "intent.threshold",
        "network.bind_port",
        "network.human_port",
        "servo.period_ms",
    ]
    assert cfg is not None  # the rest builds: the start-up checks can go on from it
