"""`make install` and the key the shipped configs name (issue 15).

The shipped /etc/hrc/human.toml and robot.toml name /etc/hrc/hrc.key; `make
install` creates it (mode 0600, the daemons' user) unless it exists, and a
staged install (DESTDIR) prints the exact command instead. Nothing here
installs into /: the key's path and owner are the Makefile's variables.
"""

from __future__ import annotations

import os
import pwd
import stat
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import require_tool

from hrc.cli import robot as robot_cli

REPO = Path(__file__).resolve().parents[1]
SHIPPED_KEY = "/etc/hrc/hrc.key"


def make(*args: str) -> subprocess.CompletedProcess[str]:
    tool = require_tool("make")
    return subprocess.run(
        [tool, "-s", "--no-print-directory", "-C", str(REPO), *args],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


def keygen() -> str:
    # The KEYGEN the Makefile runs, pointed at this checkout instead of /opt/hrc.
    return f"KEYGEN={sys.executable} -m hrc.cli.robot keygen"


def me() -> str:
    return pwd.getpwuid(os.geteuid()).pw_name


def test_the_shipped_configs_name_the_key_make_install_creates() -> None:
    for name in ("human.toml", "robot.toml"):
        assert f'key_file = "{SHIPPED_KEY}"' in (REPO / "daemons" / name).read_text()
    assert "HRC_KEY  ?= " + SHIPPED_KEY in (REPO / "Makefile").read_text()


def test_staged_install_makes_no_key_and_prints_the_command(tmp_path: Path) -> None:
    res = make("install-key", f"DESTDIR={tmp_path}")
    assert res.returncode == 0, res.stderr
    assert f"/opt/hrc/bin/hrc-robot keygen -o {SHIPPED_KEY} && chown hrc: {SHIPPED_KEY}" in (
        res.stdout
    )
    assert list(tmp_path.rglob("*")) == []  # a package must not carry anyone's secret


def test_install_runs_install_key() -> None:
    # A dry run of the staged install shows the key step (nothing runs: -n).
    res = make("-n", "install", "DESTDIR=/nonexistent-stage")
    assert res.returncode == 0, res.stderr
    assert "install-key" in res.stdout
    assert "no key staged" in res.stdout


def test_install_key_creates_a_private_key_once_and_never_overwrites(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    key = tmp_path / "hrc.key"
    res = make("install-key", f"HRC_KEY={key}", f"HRC_USER={me()}", keygen())
    assert res.returncode == 0, res.stderr
    st = key.stat()
    assert stat.S_IMODE(st.st_mode) == 0o600
    assert st.st_uid == os.geteuid()
    before = key.read_bytes()
    again = make("install-key", f"HRC_KEY={key}", f"HRC_USER={me()}", keygen())
    assert again.returncode == 0, again.stderr
    assert "kept (never overwritten)" in again.stdout
    assert key.read_bytes() == before
    # The shipped robot.toml, pointed at that key, passes check-config (run's checks).
    cfg = tmp_path / "robot.toml"
    cfg.write_text((REPO / "daemons" / "robot.toml").read_text().replace(SHIPPED_KEY, str(key)))
    assert robot_cli.main(["check-config", "--config", str(cfg)]) == 0, capsys.readouterr().err


def test_install_key_says_what_to_run_when_it_cannot(tmp_path: Path) -> None:
    key = tmp_path / "no-such-folder" / "hrc.key"
    res = make("install-key", f"HRC_KEY={key}", f"HRC_USER={me()}", keygen())
    assert res.returncode != 0
    assert f"run: {sys.executable} -m hrc.cli.robot keygen -o {key}" in res.stdout
    assert not key.exists()
