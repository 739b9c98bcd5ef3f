"""Key files: format, permissions (chmod), generation, keygen, [security] config, load_security."""

from __future__ import annotations

import logging
import os
import stat
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hrc.cli.robot import main as robot_main
from hrc.errors import ConfigError
from hrc.human.config import load_human_config
from hrc.robot.config import load_robot_config
from hrc.security import InsecureNag, SecurityConfig, generate_key_file, load_security
from hrc.security.context import require_explicit
from hrc.security.keyfile import KeyMaterial, format_key, parse_key_text, read_key_file
from hrc.wire import MacTrailer

SECRET = bytes(range(32))


def write_key(path: Path, text: str, mode: int = 0o600) -> Path:
    path.write_text(text)
    path.chmod(mode)
    return path


def test_generated_key_file_is_private_and_reads_back(tmp_path: Path) -> None:
    p = tmp_path / "hrc.key"
    key = generate_key_file(p, 7)
    assert stat.S_IMODE(p.stat().st_mode) == 0o600
    back = read_key_file(p)
    assert back.key_id == 7 and back.secret == key.secret and len(back.secret) == 32
    assert key.secret.hex() not in repr(back)  # repr never shows the secret
    assert generate_key_file(tmp_path / "b.key").secret != key.secret


def test_generation_never_overwrites(tmp_path: Path) -> None:
    p = write_key(tmp_path / "old.key", "keep me")
    with pytest.raises(ConfigError, match="exists already"):
        generate_key_file(p)
    assert p.read_text() == "keep me"


def test_generation_ignores_a_permissive_umask(tmp_path: Path) -> None:
    old = os.umask(0)
    try:
        generate_key_file(tmp_path / "k")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "k").stat().st_mode) == 0o600


@pytest.mark.parametrize("mode", [0o640, 0o604, 0o620, 0o602, 0o644, 0o666, 0o700 | 0o060])
def test_group_or_world_access_is_refused_with_the_fix(tmp_path: Path, mode: int) -> None:
    p = write_key(tmp_path / "k", format_key(KeyMaterial(1, SECRET)), mode)
    with pytest.raises(ConfigError) as e:
        read_key_file(p)
    assert str(p) in str(e.value) and f"chmod 600 {p}" in str(e.value)


@pytest.mark.parametrize("mode", [0o600, 0o400])
def test_owner_only_modes_are_accepted(tmp_path: Path, mode: int) -> None:
    p = write_key(tmp_path / "k", format_key(KeyMaterial(2, SECRET)), mode)
    assert read_key_file(p) == KeyMaterial(2, SECRET, str(p))


def test_missing_file_and_directory_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"does not exist.*keygen"):
        read_key_file(tmp_path / "nope")
    d = tmp_path / "dir"
    d.mkdir(mode=0o700)
    with pytest.raises(ConfigError, match="not a regular file"):
        read_key_file(d)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("", "exactly one"),
        ("# only a comment\n", "exactly one"),
        (f"hrc-key-v1 1 {SECRET.hex()}\nhrc-key-v1 2 {SECRET.hex()}\n", "exactly one"),
        (f"hrc-key-v1 1 {SECRET.hex()[:-2]}\n", "wrong key length"),
        (f"hrc-key-v1 1 {SECRET.hex()}00\n", "wrong key length"),
        ("hrc-key-v1 1 " + "zz" * 32 + "\n", "not hexadecimal"),
        (f"hrc-key-v1 256 {SECRET.hex()}\n", "0..255"),
        (f"hrc-key-v1 -1 {SECRET.hex()}\n", "0..255"),
        (f"hrc-key-v2 1 {SECRET.hex()}\n", "expected"),
        (SECRET.hex() + "\n", "expected"),
    ],
)
def test_malformed_key_files_are_refused(tmp_path: Path, text: str, match: str) -> None:
    p = write_key(tmp_path / "k", text)
    with pytest.raises(ConfigError, match=match) as e:
        read_key_file(p)
    assert str(p) in str(e.value)


def test_binary_junk_is_refused(tmp_path: Path) -> None:
    p = tmp_path / "k"
    p.write_bytes(b"\xff\xfe" * 40)
    p.chmod(0o600)
    with pytest.raises(ConfigError, match="UTF-8"):
        read_key_file(p)


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=300))
def test_parse_never_crashes(text: str) -> None:
    try:
        key = parse_key_text(text)
    except ConfigError:
        return
    assert 0 <= key.key_id <= 255 and len(key.secret) == 32


@settings(max_examples=50, deadline=None)
@given(kid=st.integers(0, 255), secret=st.binary(min_size=32, max_size=32))
def test_format_round_trips(kid: int, secret: bytes) -> None:
    assert parse_key_text(format_key(KeyMaterial(kid, secret))) == KeyMaterial(kid, secret)


def test_keygen_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "cli.key"
    assert robot_main(["keygen", "-o", str(p), "--id", "9"]) == 0
    key = read_key_file(p)
    assert key.key_id == 9
    assert key.secret.hex() not in capsys.readouterr().out
    assert robot_main(["keygen", "-o", str(p)]) != 0  # exists: refused
    assert read_key_file(p) == key


def test_security_config_rules() -> None:
    with pytest.raises(ValueError, match="contradict"):
        SecurityConfig(key_file="/k", insecure=True)
    with pytest.raises(ValueError, match="needs a key_file"):
        SecurityConfig(previous_key_file="/k")
    with pytest.raises(ValueError, match="same file"):
        SecurityConfig(key_file="/k", previous_key_file="/k")
    with pytest.raises(ValueError, match="replay_window"):
        SecurityConfig(replay_window=1)


def test_run_needs_a_key_or_explicit_insecure() -> None:
    with pytest.raises(ConfigError, match="insecure = true") as e:
        require_explicit(SecurityConfig(), "robot.toml")
    assert "robot.toml" in str(e.value)
    require_explicit(SecurityConfig(insecure=True))
    require_explicit(SecurityConfig(key_file="/etc/hrc/hrc.key"))


def test_load_security_with_rotation(tmp_path: Path) -> None:
    new, old = tmp_path / "new.key", tmp_path / "old.key"
    generate_key_file(new, 2)
    generate_key_file(old, 1)
    sec = load_security(SecurityConfig(key_file=str(new), previous_key_file=str(old)))
    assert isinstance(sec.trailer, MacTrailer)
    assert sec.trailer.send_id == 2 and sec.trailer.key_ids == (1, 2)
    assert not sec.insecure and sec.guard is not None
    status = sec.status()
    assert status == {"mode": "mac", "key_id": 2, "accepted_key_ids": "1,2", "drop_replay": 0}
    assert not any(str(tmp_path) in str(v) for v in status.values())  # no paths in status
    same = tmp_path / "same.key"
    generate_key_file(same, 2)
    with pytest.raises(ConfigError, match="same key id"):
        load_security(SecurityConfig(key_file=str(new), previous_key_file=str(same)))


def test_insecure_mode_warns_at_start_and_every_minute(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.WARNING, logger="hrc.security")
    sec = load_security(SecurityConfig(insecure=True), now_s=100.0)
    assert sec.insecure and sec.status()["mode"] == "INSECURE"
    assert len([r for r in caplog.records if "INSECURE" in r.message]) == 1
    for t in (110.0, 159.9):
        sec.tick(t)
    assert len(caplog.records) == 1
    sec.tick(160.0)
    sec.tick(200.0)
    sec.tick(220.0)
    assert len(caplog.records) == 3
    assert all(r.levelno == logging.WARNING for r in caplog.records)


def test_nag_counts() -> None:
    nag = InsecureNag("x", interval_s=1.0, logger=logging.getLogger("test.nag"))
    assert nag.tick(0.0) and not nag.tick(0.5) and nag.tick(1.0)
    assert nag.count == 2


def test_config_files_resolve_relative_key_paths(tmp_path: Path) -> None:
    (tmp_path / "robot.toml").write_text(
        '[intent]\nmodel = "bundled:intent.onnx"\n[security]\nkey_file = "keys/hrc.key"\n'
    )
    cfg = load_robot_config(tmp_path / "robot.toml")
    assert cfg.security.key_file == str(tmp_path / "keys" / "hrc.key")
    (tmp_path / "human.toml").write_text(
        '[glove]\nkind = "sim"\n[mocap]\nkind = "sim"\n'
        '[security]\nkey_file = "a.key"\nprevious_key_file = "/abs/b.key"\n'
    )
    hc = load_human_config(tmp_path / "human.toml")
    assert hc.security.key_file == str(tmp_path / "a.key")
    assert hc.security.previous_key_file == "/abs/b.key"


def test_shipped_configs_say_how_they_authenticate() -> None:
    root = Path(__file__).resolve().parents[1] / "daemons"
    assert load_human_config(root / "human.toml").security.key_file == "/etc/hrc/hrc.key"
    assert load_human_config(root / "human-sim.toml").security.insecure
    assert load_robot_config(root / "robot.toml").security.key_file == "/etc/hrc/hrc.key"
    assert load_robot_config(root / "robot-sim.toml").security.insecure
