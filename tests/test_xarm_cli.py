"""``hrc-robot sim-arm``: ports on stdout, recording on SIGUSR1 and on exit."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from conftest import wait_until

from hrc.cli.robot import main
from hrc.xarm import uds_files, wire
from hrc.xarm.record import read_records

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(autouse=True)
def no_uds_redirect() -> Iterator[None]:
    assert uds_files() == []
    yield
    assert uds_files() == []


def start(*args: str) -> tuple[subprocess.Popen[str], dict[str, int]]:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(
        [sys.executable, "-m", "hrc.cli.robot", "sim-arm", "--port", "0", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    assert proc.stdout is not None
    line = proc.stdout.readline()
    assert line, proc.stderr.read() if proc.stderr else ""
    return proc, json.loads(line)


def ask(sock: socket.socket, trans_id: int, code: int, payload: bytes = b"") -> bytes:
    sock.sendall(wire.encode_request(trans_id, 2, code, payload))
    data = b""
    while len(data) < 6 or len(data) < 6 + int.from_bytes(data[4:6], "big"):
        chunk = sock.recv(4096)
        assert chunk
        data += chunk
    return wire.decode_reply(data)[4]


def wait_file(path: Path) -> None:
    wait_until(path.exists, what=f"{path} to be written")


@pytest.mark.parametrize("suffix", [".csv", ".npz"])
def test_sim_arm_records_on_sigusr1_and_exits_0_on_sigterm(tmp_path: Path, suffix: str) -> None:
    rec = tmp_path / f"cmds{suffix}"
    proc, ports = start("--record", str(rec), "--latency-ms", "1", "--speed-limit-deg-s", "90")
    try:
        assert set(ports) == {"host", "control", "normal", "rich", "real"}
        assert all(ports[k] > 0 for k in ("control", "normal", "rich", "real"))
        with socket.create_connection(("127.0.0.1", ports["control"]), timeout=2) as s:
            version = ask(s, 1, 1)
            assert version.startswith(b"6,6,")
            t = time.monotonic()
            ask(s, 2, 11, bytes([8, 1]))
            assert time.monotonic() - t >= 0.001  # --latency-ms 1
        proc.send_signal(signal.SIGUSR1)
        wait_file(rec)
        assert [r.code for r in read_records(rec)] == [1, 11]
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=5) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert len(read_records(rec)) == 2


def test_sim_arm_seconds_and_bad_arguments(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["sim-arm", "--record", "out.txt"])
    with pytest.raises(SystemExit):
        main(["sim-arm", "--report-ports", "1,2"])
    assert main(["sim-arm", "--port", "0", "--seconds", "0.05"]) == 0
    out = json.loads(capsys.readouterr().out.splitlines()[0])
    assert out["control"] > 0


def test_sim_arm_refuses_confusable_ports() -> None:
    assert main(["sim-arm", "--port", "40000", "--report-ports", "40001,40002,40003"]) == 2
