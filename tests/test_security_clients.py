"""Status and ping clients with a key: they read the daemon's key and get answers;
with CRC-32 (or another key) a keyed daemon answers nothing; a key file the client
cannot read is a clear error naming it."""

from __future__ import annotations

import asyncio
import json
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from conftest import free_port

from hrc.cli import human as human_cli
from hrc.cli import robot as robot_cli
from hrc.errors import ConfigError, TransportError
from hrc.human.config import load_human_config
from hrc.human.daemon import HumanDaemon
from hrc.human.status_client import query_status
from hrc.ops.peer import ping
from hrc.ops.status_server import StatusServer
from hrc.security import client_trailer, generate_key_file, key_file_trailer
from hrc.wire import CRC32, MacTrailer

TIMEOUT = 20.0




def human_config(tmp: Path, port: int, key: Path) -> Path:
    p = tmp / "human.toml"
    p.write_text(
        f'[network]\nbind_host = "127.0.0.1"\nbind_port = {port}\nallow = ["127.0.0.1/32"]\n'
        '[glove]\nkind = "sim"\nseed = 3\n[mocap]\nkind = "sim"\nseed = 3\n'
        f'[security]\nkey_file = "{key.name}"\n'  # relative: resolved from the config's folder
    )
    return p


class _DaemonThread:
    """The human daemon on its own event loop, so CLI code (asyncio.run) can ask it."""

    def __init__(self, cfg: Path) -> None:
        self.daemon = HumanDaemon(load_human_config(cfg))
        self.loop = asyncio.new_event_loop()
        self.ready = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        async def main() -> None:
            task = asyncio.create_task(self.daemon.run())
            await self.daemon.ready.wait()
            self.ready.set()
            await task

        self.loop.run_until_complete(main())

    def __enter__(self) -> HumanDaemon:
        self.thread.start()
        assert self.ready.wait(TIMEOUT)
        return self.daemon

    def __exit__(self, *exc: object) -> None:
        self.loop.call_soon_threadsafe(self.daemon.stop)
        self.thread.join(TIMEOUT)
        self.loop.close()


@pytest.fixture
def keyed_human(tmp_path: Path) -> Iterator[tuple[Path, int, Path]]:
    key = tmp_path / "hrc.key"
    generate_key_file(key, 5)
    port = free_port()
    cfg = human_config(tmp_path, port, key)
    with _DaemonThread(cfg):
        yield cfg, port, key


def test_status_and_ping_with_the_daemons_key(keyed_human: tuple[Path, int, Path]) -> None:
    cfg, port, _ = keyed_human
    trailer = client_trailer(load_human_config(cfg).security)
    assert isinstance(trailer, MacTrailer) and trailer.key_ids == (5,)

    async def ask() -> None:
        st = await query_status("127.0.0.1", port, timeout_s=2.0, trailer=trailer)
        assert st.counters["security_mode"] == "mac"
        samples = await ping("127.0.0.1", port, count=3, timeout_s=2.0, trailer=trailer)
        assert len(samples) == 3
        with pytest.raises(TransportError, match="key"):  # CRC-32: dropped, unanswered
            await query_status("127.0.0.1", port, timeout_s=0.4)
        with pytest.raises(TransportError):
            await ping("127.0.0.1", port, count=2, timeout_s=0.3)
        stranger = MacTrailer({5: bytes(32)}, 5)
        with pytest.raises(TransportError):
            await query_status("127.0.0.1", port, timeout_s=0.4, trailer=stranger)

    asyncio.run(asyncio.wait_for(ask(), TIMEOUT))


def test_hrc_human_status_reads_the_key_from_the_config(
    keyed_human: tuple[Path, int, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    cfg, port, key = keyed_human
    assert human_cli.main(["status", "--config", str(cfg), "--timeout", "2"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["security_mode"] == "mac" and out["security_key_id"] == 5
    # --port and --key, no config:
    args = ["status", "--port", str(port), "--key", str(key), "--timeout", "2"]
    assert human_cli.main(args) == 0
    assert json.loads(capsys.readouterr().out)["security_mode"] == "mac"


def test_an_unreadable_key_file_is_an_error_naming_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    key = tmp_path / "hrc.key"
    generate_key_file(key, 5)
    key.chmod(0o640)
    cfg = human_config(tmp_path, free_port(), key)
    with pytest.raises(ConfigError, match="chmod 600") as info:
        client_trailer(load_human_config(cfg).security)
    assert str(key) in str(info.value)
    assert human_cli.main(["status", "--config", str(cfg)]) == 2
    assert str(key) in capsys.readouterr().err
    missing = tmp_path / "none.key"
    assert robot_cli.main(["status", "--port", "1", "--key", str(missing)]) == 2
    assert str(missing) in capsys.readouterr().err
    with pytest.raises(ConfigError, match=str(missing)):
        key_file_trailer(str(missing))


class _StatusUdp(asyncio.DatagramProtocol):
    """A robot daemon's status socket: a StatusServer behind UDP on loopback."""

    def __init__(self, server: StatusServer) -> None:
        self.server = server
        self.transport: Any = None

    def connection_made(self, transport: Any) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        reply = self.server.answer(data, addr, lambda: {"frames": 7})
        if reply:
            self.transport.sendto(reply, addr)


def test_hrc_robot_status_uses_the_robot_configs_key(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    key = tmp_path / "hrc.key"
    generate_key_file(key, 9)
    server = StatusServer(trailer=key_file_trailer(str(key)))
    port = free_port()
    cfg = tmp_path / "robot.toml"
    cfg.write_text(
        f'[network]\nbind_host = "127.0.0.1"\nbind_port = {port}\n'
        '[intent]\nmodel = "bundled:intent.onnx"\n'
        '[responses]\nwave = "bundled:wave.promp"\ngrab = "bundled:grab.promp"\n'
        '[security]\nkey_file = "hrc.key"\n'
    )
    loop = asyncio.new_event_loop()
    started = threading.Event()

    def serve() -> None:
        async def main() -> None:
            await loop.create_datagram_endpoint(
                lambda: _StatusUdp(server), local_addr=("127.0.0.1", port)
            )
            started.set()
            await asyncio.to_thread(stop.wait)  # serve until the test is done

        loop.run_until_complete(main())

    stop = threading.Event()
    t = threading.Thread(target=serve, daemon=True)
    t.start()
    try:
        assert started.wait(TIMEOUT)
        assert robot_cli.main(["status", "--config", str(cfg), "--timeout", "10"]) == 0
        assert json.loads(capsys.readouterr().out)["frames"] == 7
        assert robot_cli.main(["status", "--port", str(port), "--timeout", "0.3"]) == 2
        assert "key" in capsys.readouterr().err
        assert server.counters["answered"] == 1  # the CRC request got nothing
    finally:
        stop.set()
        t.join(TIMEOUT)
        loop.close()


def test_client_trailer_without_a_key_is_crc32(tmp_path: Path) -> None:
    p = tmp_path / "human.toml"
    p.write_text('[glove]\nkind = "sim"\n[mocap]\nkind = "sim"\n[security]\ninsecure = true\n')
    assert client_trailer(load_human_config(p).security) is CRC32
