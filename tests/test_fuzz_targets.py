"""Hostile input for every parser that takes outside bytes: a short run of the
mutational fuzzer (the same code as ``hrc-robot fuzz --minutes N``), hypothesis
over arbitrary bytes per target, the msgpack unpacker's size and depth limits,
and the fuzzer's own crash detection."""

from __future__ import annotations

import contextlib
import json
import random
import tomllib
import tracemalloc
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from hrc.bench import fuzz
from hrc.cli.robot import main as robot_main
from hrc.errors import ConfigError, DecodeError
from hrc.wire import decode_datagram
from hrc.wire.constants import CONTROL_MAX_BODY
from hrc.wire.vectors import control_raw

TARGETS = fuzz.targets()
NAMES = sorted(TARGETS)


def test_every_parser_named_in_the_issue_has_a_target() -> None:
    assert set(NAMES) == {
        "datagram",
        "control-body",
        "glove-framer",
        "pcap",
        "pcapng",
        "grammar",
        "demo-csv",
        "robot-config",
        "human-config",
        "datagram-mac",
        "key-file",
        "capture-tools",
        "udp-demux",
        "toml",
    }


@pytest.mark.parametrize("name", NAMES)
def test_seeds_are_valid_inputs(name: str) -> None:
    t = TARGETS[name]
    for s in t.seeds:
        t.run(s)  # a seed the parser rejects would make the fuzz start nowhere


@pytest.mark.parametrize("name", NAMES)
def test_short_fuzz_run_finds_no_crash(name: str) -> None:
    r = fuzz.fuzz_target(TARGETS[name], 30.0, seed=7, max_execs=1500)
    assert r.execs == 1500
    assert r.crashes == [], r.crashes[:3]
    if TARGETS[name].allowed:
        assert sum(r.rejected.values()) > 0  # the mutations do reach the checks


@pytest.mark.parametrize("name", NAMES)
@given(data=st.binary(max_size=600))
def test_arbitrary_bytes_raise_only_the_documented_error(name: str, data: bytes) -> None:
    t = TARGETS[name]
    with contextlib.suppress(t.allowed):
        t.run(data)


def nested(depth: int) -> bytes:
    return b"\x81\xa4type" + b"\x91" * depth + b"\x01"  # {"type": [[[...1...]]]}


@pytest.mark.parametrize(
    ("body", "reason"),
    [
        (nested(2), "bad_message_type"),  # {"type": [[1]]}: depth 4, the most allowed
        (nested(3), "too_deep"),
        (nested(CONTROL_MAX_BODY - 8), "too_deep"),  # the deepest a body can be
        (b"\x91" * 1020 + b"\x01", "bad_msgpack"),  # not a map
        (b"\xdd\xff\xff\xff\xff", "bad_msgpack"),  # array32 claiming 4 G entries
        (b"\xdf\xff\xff\xff\xff", "bad_msgpack"),  # map32 likewise
        (b"\xdb\xff\xff\xff\xff", "bad_msgpack"),  # str32 claiming 4 GB
        (b"\xc6\xff\xff\xff\xff", "bad_msgpack"),  # bin32 likewise
        (b"\xd4\x01\x00", "bad_msgpack"),  # ext types are refused
        (b"\x81\xa4type\xa6status" * 2, "bad_msgpack"),  # trailing data
        (b"\xde\x00\x41" + b"\x00" * 130, "bad_msgpack"),  # 65 keys > max_map_len
    ],
)
def test_msgpack_size_and_depth_limits(body: bytes, reason: str) -> None:
    data = control_raw(body)
    tracemalloc.start()
    try:
        with pytest.raises(DecodeError) as e:
            decode_datagram(data)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert e.value.reason == reason
    # Refused before allocating what the body claims (4 G entries would be 32 GB):
    # the whole decode stays within a few pages whatever the claim.
    assert peak < 256 * 1024, peak


def test_an_oversized_body_is_refused_before_unpacking() -> None:
    with pytest.raises(DecodeError) as e:
        decode_datagram(control_raw(b"\x90" * (CONTROL_MAX_BODY + 1)))
    assert e.value.reason == "oversized"


def test_the_fuzzer_reports_crashes_with_their_input(tmp_path: Path) -> None:
    def fragile(data: bytes) -> None:
        if b"\x42" in data:
            raise IndexError("planted bug")
        if len(data) > 3:
            raise DecodeError("long")

    t = fuzz.Target("fragile", fragile, [b"\x00\x01"], (DecodeError,), 64)
    r = fuzz.fuzz_target(t, 10.0, seed=1, max_execs=3000, crash_dir=tmp_path)
    assert r.crashes and all("planted bug" in c["error"] for c in r.crashes)
    saved = [Path(c["file"]).read_bytes() for c in r.crashes]
    assert all(b"\x42" in s for s in saved)
    assert r.rejected["long"] > 0 and r.accepted > 0


@given(st.binary(max_size=200), st.integers(0, 2**32), st.integers(1, 300))
def test_mutations_respect_the_size_cap_and_the_seed(data: bytes, seed: int, cap: int) -> None:
    a = fuzz.mutate(random.Random(seed), data, [data, b"xyz"], cap)
    b = fuzz.mutate(random.Random(seed), data, [data, b"xyz"], cap)
    assert a == b and len(a) <= cap


def test_cli_fuzz_smoke(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "fuzz.json"
    rc = robot_main(["fuzz", "--minutes", "0.01", "--target", "datagram", "--json", str(out)])
    assert rc == 0
    report = json.loads(out.read_text())
    assert report["datagram"]["execs"] > 100 and report["datagram"]["crashes"] == []
    assert "datagram" in capsys.readouterr().out


def test_the_toml_target_reaches_the_nesting_that_crashed_tomllib() -> None:
    """The config targets never nested deep enough to find tomllib's RecursionError;
    the toml target's seeds and mutations do (here against bare tomllib)."""

    def bare(data: bytes) -> None:
        try:
            tomllib.loads(data.decode("utf-8"))
        except (UnicodeDecodeError, tomllib.TOMLDecodeError):
            raise ConfigError("rejected") from None

    t = TARGETS["toml"]
    # Named like the real target: the same mutations as ``hrc-robot fuzz --target toml``.
    r = fuzz.fuzz_target(
        fuzz.Target("toml", bare, t.seeds, t.allowed, t.max_len), 60.0, seed=7, max_execs=1500
    )
    assert any("RecursionError" in c["error"] for c in r.crashes), r.crashes
    # ... and through the loader the same inputs are one ConfigError each.
    for c in r.crashes:
        with pytest.raises(ConfigError, match="nested too deep"):
            t.run(bytes.fromhex(c["input_hex"]))
