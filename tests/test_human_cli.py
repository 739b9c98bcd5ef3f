"""hrc-human run / check-config / status / calibrate, as a user runs them."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import WAIT_S, free_port, wait_until

from hrc.cli import human
from hrc.human.config import load_human_config
from hrc.mocap.sim import SIM_TABLE

REPO = Path(__file__).resolve().parents[1]


def _sim_config(tmp_path: Path, port: int) -> Path:
    text = (REPO / "daemons" / "human-sim.toml").read_text()
    cfg = tmp_path / "human.toml"
    cfg.write_text(text.replace("bind_port = 47700", f"bind_port = {port}"))
    return cfg


def test_check_config_accepts_the_shipped_files(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert human.main(["check-config", "--config", str(REPO / "daemons" / "human-sim.toml")]) == 0
    assert "glove" in capsys.readouterr().out
    # human.toml names the key `make install` creates; here a tmp key stands in for it.
    key = tmp_path / "hrc.key"
    assert human.main(["keygen", "-o", str(key)]) == 0
    cfg = tmp_path / "human.toml"
    shipped = (REPO / "daemons" / "human.toml").read_text()
    cfg.write_text(shipped.replace("/etc/hrc/hrc.key", str(key)))
    capsys.readouterr()
    rc = human.main(["check-config", "--config", str(cfg)])
    out = capsys.readouterr()
    try:
        import vicon_dssdk  # noqa: F401, PLC0415
    except ImportError:
        # Its mocap is a Vicon: without the SDK that is its one problem, and run would stop.
        assert rc == 78
        assert [ln.split(": ", 2)[1] for ln in out.err.splitlines()[:-1]] == ["[mocap] kind"]
    else:
        assert rc == 0, out.err
        assert "glove" in out.out


def test_check_config_names_the_key_and_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[network]\nbind_port = 70000\n")
    assert human.main(["check-config", "--config", str(bad)]) == 78  # EX_CONFIG
    err = capsys.readouterr().err
    # Every problem, not just the first: the bad port and the missing [glove] table.
    assert f"{bad}: [network] bind_port: must be in 1..65535, got 70000 (fix: " in err
    assert f"{bad}: glove: missing required key (fix: add it" in err
    assert err.splitlines()[-1] == f"hrc-human: check-config: {bad}: 2 configuration problems"


def test_calibrate_recovers_the_simulated_table(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = _sim_config(tmp_path, free_port())
    before = cfg.read_text()
    assert human.main(["calibrate", "--config", str(cfg), "--seconds", "0.5"]) == 0
    table = load_human_config(cfg).table
    assert table is not None
    assert np.allclose(table.origin_mm, SIM_TABLE.origin_mm, atol=3.0)
    assert np.allclose(table.rotation, SIM_TABLE.rotation, atol=5e-3)
    # Everything else in the file, comments included, is kept.
    assert all(line in cfg.read_text() for line in before.splitlines() if line.startswith("#"))


def test_run_status_and_sigterm(tmp_path: Path) -> None:
    port = free_port()
    cfg = _sim_config(tmp_path, port)
    cap = tmp_path / "s.pcapng"
    proc = subprocess.Popen(
        [sys.executable, "-m", "hrc.cli.human", "run", "--config", str(cfg), "--capture", str(cap)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=REPO,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    answers: list[dict[str, object]] = []

    def streaming() -> bool:
        """Ask as a user would; True once both sources show in the rates."""
        assert proc.poll() is None, "hrc-human run exited"
        r = subprocess.run(
            [sys.executable, "-m", "hrc.cli.human", "status", "--config", str(cfg)],
            capture_output=True,
            text=True,
            timeout=WAIT_S,
            check=False,
            cwd=REPO,
        )
        if r.returncode != 0:
            return False  # not answering yet (still starting)
        answers.append(json.loads(r.stdout))
        rates = (answers[-1].get("glove_rate_hz", 0), answers[-1].get("mocap_rate_hz", 0))
        return all(isinstance(x, float | int) and x > 0 for x in rates)

    try:
        # Bounded: a daemon that never answers, or never streams, fails here.
        wait_until(streaming, timeout_s=2 * WAIT_S, what="status showing glove and mocap rates")
        out = answers[-1]
        assert out["subscribers"] == 0
    finally:
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=WAIT_S)
    assert proc.returncode == 0, err
    assert cap.stat().st_size > 0


def test_status_of_nothing_is_a_clear_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert human.main(["status", "--port", str(free_port()), "--timeout", "0.3"]) == 2
    assert capsys.readouterr().err.startswith("hrc-human: ")
