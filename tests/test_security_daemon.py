"""The human daemon over loopback with a key: an authenticated robot gets MAC-sealed
FRAMEs; an unauthenticated or wrongly keyed sender is dropped and counted; insecure
mode works and warns."""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from conftest import async_wait_until, free_port

from hrc.errors import DecodeError
from hrc.human.config import load_human_config
from hrc.human.daemon import HumanDaemon
from hrc.security import generate_key_file, read_key_file
from hrc.wire import (
    CRC32,
    ControlDatagram,
    FrameDatagram,
    MacTrailer,
    Subscribe,
    Trailer,
    decode_datagram,
    encode_control,
)

TIMEOUT = 20.0




def config(tmp: Path, port: int, security: str) -> Path:
    p = tmp / "human.toml"
    p.write_text(
        f'[network]\nbind_host = "127.0.0.1"\nbind_port = {port}\nallow = ["127.0.0.1/32"]\n'
        f'[glove]\nkind = "sim"\nseed = 3\n[mocap]\nkind = "sim"\nseed = 3\n'
        f"[security]\n{security}\n"
    )
    return p


class Robot(asyncio.DatagramProtocol):
    def __init__(self, trailer: Trailer) -> None:
        self.trailer = trailer
        self.frames: list[FrameDatagram] = []
        self.undecodable = 0
        self.transport: Any = None

    def connection_made(self, transport: Any) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        try:
            d = decode_datagram(data, self.trailer)
        except DecodeError:
            self.undecodable += 1
            return
        if isinstance(d, FrameDatagram):
            self.frames.append(d)

    def subscribe(self, port: int, session: int, seq: int = 1) -> None:
        msg = ControlDatagram(session, seq, Subscribe(lease_ms=3000, name="t"))
        self.transport.sendto(encode_control(msg, self.trailer), ("127.0.0.1", port))


async def _run(
    cfg: Path, port: int, robots: list[Robot], until: Callable[[HumanDaemon], object]
) -> HumanDaemon:
    """The daemon with these robots subscribing, until ``until(daemon)`` holds (bounded)."""
    d = HumanDaemon(load_human_config(cfg))
    task = asyncio.create_task(d.run())
    await asyncio.wait_for(d.ready.wait(), TIMEOUT)
    loop = asyncio.get_running_loop()
    for k, r in enumerate(robots):
        await loop.create_datagram_endpoint(lambda r=r: r, local_addr=("127.0.0.1", 0))
        r.subscribe(port, 0x100 + k)
    await async_wait_until(lambda: until(d), what="the scenario's condition")
    d.stop()
    await asyncio.wait_for(task, TIMEOUT)
    for r in robots:
        r.transport.close()
    return d


def test_authenticated_pair_and_strangers_dropped(tmp_path: Path) -> None:
    key = tmp_path / "hrc.key"
    generate_key_file(key, 4)
    km = read_key_file(key)
    port = free_port()
    cfg = config(tmp_path, port, f'key_file = "{key}"')
    good = Robot(MacTrailer({4: km.secret}, 4))
    crc = Robot(CRC32)
    wrong = Robot(MacTrailer({4: bytes(32)}, 4))

    def done(d: HumanDaemon) -> bool:
        c = d.status_counters()
        seen = c.get("control_rx_bad_bad_trailer_kind", 0) + c.get("control_rx_bad_bad_trailer", 0)
        return len(good.frames) > 30 and seen >= 2

    d = asyncio.run(_run(cfg, port, [good, crc, wrong], done))
    assert len(good.frames) > 30 and good.undecodable == 0  # every FRAME verifies
    assert crc.frames == [] and wrong.frames == []  # no lease, no FRAMEs, no reply
    c = d.status_counters()
    assert c["control_rx_bad_bad_trailer_kind"] == 1
    assert c["control_rx_bad_bad_trailer"] == 1
    assert c["control_subscribed"] == 1
    assert c["security_mode"] == "mac" and c["security_key_id"] == 4
    assert not any(str(tmp_path) in str(v) for v in c.values())  # no key paths in status
    assert not d.status_line().startswith("INSECURE")


def test_insecure_mode_works_and_warns(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.WARNING, logger="hrc.security")
    port = free_port()
    cfg = config(tmp_path, port, "insecure = true")
    robot = Robot(CRC32)
    d = asyncio.run(_run(cfg, port, [robot], lambda _d: len(robot.frames) > 10))
    assert len(robot.frames) > 10
    assert any("INSECURE" in r.message for r in caplog.records)
    assert d.status_counters()["security_mode"] == "INSECURE"
    assert d.status_line().startswith("INSECURE")


def test_a_bad_key_file_stops_the_daemon_at_start(tmp_path: Path) -> None:
    key = tmp_path / "hrc.key"
    generate_key_file(key)
    key.chmod(0o644)
    cfg = config(tmp_path, free_port(), f'key_file = "{key}"')
    from hrc.errors import ConfigError  # noqa: PLC0415

    with pytest.raises(ConfigError, match="chmod 600"):
        HumanDaemon(load_human_config(cfg))
