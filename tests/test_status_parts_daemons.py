"""`hrc-human status` and `hrc-robot status` against both daemons on loopback with
every tap on (MCAP into tmp_path, LSL on this host, zenoh on a free loopback TCP
port) and both dashboards: the answers come in parts and are put back together,
security and loss counters come first, `--json` shows every counter (zeros
included), the robot reports its taps, and a client that reads one datagram
still gets a valid status with the highest-ranked counters."""

from __future__ import annotations

import asyncio
import json
import os
import socket
import uuid
from pathlib import Path
from typing import Any

import pytest
from conftest import async_wait_until, free_port

from hrc.cli import human as human_cli
from hrc.cli import robot as robot_cli
from hrc.dashboard.config import DashboardConfig
from hrc.human.config import HumanConfig, NetworkConfig, SimGloveConfig
from hrc.human.daemon import HumanDaemon
from hrc.mocap.config import SimMocapConfig
from hrc.models import INTENT, RESPONSES, bundled
from hrc.ops.status_server import flatten_status
from hrc.robot.config import IntentConfig, ResponsesConfig, RobotConfig, RobotNetworkConfig
from hrc.robot.daemon import RobotDaemon
from hrc.taps.config import TapsConfig
from hrc.wire import ControlDatagram, Status, StatusRequest, decode_datagram, encode_control
from hrc.wire.status_rank import counter_class, is_zero

RUN = uuid.uuid4().hex[:12]
TAPS = ("mcap", "lsl", "zenoh")


@pytest.fixture(scope="module", autouse=True)
def lsl_on_this_host(tmp_path_factory: pytest.TempPathFactory) -> None:
    """LSL kept on this machine (as tests/test_taps_lsl.py), a session of this run only."""
    pytest.importorskip("pylsl")
    pytest.importorskip("zenoh")
    pytest.importorskip("mcap")
    cfg = tmp_path_factory.mktemp("lsl") / "lsl_api.cfg"
    cfg.write_text(
        "[ports]\nIPv6 = disable\n"
        "[multicast]\nResolveScope = machine\nListenAddress = 127.0.0.1\n"
        f"[lab]\nSessionID = hrc-status-{RUN}\nKnownPeers = {{127.0.0.1}}\n"
        "[log]\nlevel = -2\n",
        encoding="utf-8",
    )
    os.environ.setdefault("LSLAPICFG", str(cfg))  # liblsl reads it once per process


def taps(tmp: Path, role: str) -> TapsConfig:
    return TapsConfig(
        mcap_path=str(tmp / f"{role}.mcap"),
        lsl=True,
        lsl_source_id=f"hrc-status-{RUN}-{role}",
        zenoh_listen=(f"tcp/127.0.0.1:{free_port()}",),
    )


def dashboard() -> DashboardConfig:
    return DashboardConfig(enabled=True, bind=f"127.0.0.1:{free_port()}")


def configs(tmp: Path) -> tuple[HumanConfig, RobotConfig]:
    human_port = free_port()
    human = HumanConfig(
        network=NetworkConfig(bind_port=human_port),
        glove=SimGloveConfig(seed=3),
        mocap=SimMocapConfig(),
        taps=taps(tmp, "human"),
        dashboard=dashboard(),
    )
    robot = RobotConfig(
        intent=IntentConfig(model=str(bundled(INTENT))),
        network=RobotNetworkConfig(human_port=human_port, bind_port=free_port()),
        responses=ResponsesConfig(**{g: str(bundled(f)) for g, f in RESPONSES.items()}),
        taps=taps(tmp, "robot"),
        dashboard=dashboard(),
    )
    return human, robot


def robot_counters(rd: RobotDaemon) -> dict[str, Any]:
    """What the robot's status server flattens (hrc.ops.status_server)."""
    server = rd.status_server
    return flatten_status(
        {**rd.ops_status(), "status_server": {**server.counters, **server.answers.counters}}
    )


async def cli(main: Any, args: list[str], capsys: pytest.CaptureFixture[str]) -> Any:
    """Run a CLI's ``main`` off the loop (it runs its own), its stdout as JSON."""
    rc = await asyncio.to_thread(main, args)
    out = capsys.readouterr()
    assert rc == 0, out.err
    return json.loads(out.out)


async def one_datagram(port: int) -> Status:
    """What a v1.0 client gets: a plain status_request, the first datagram back."""
    loop = asyncio.get_running_loop()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.setblocking(False)
        s.bind(("127.0.0.1", 0))
        s.sendto(encode_control(ControlDatagram(0x51, 1, StatusRequest())), ("127.0.0.1", port))
        data, _ = await asyncio.wait_for(loop.sock_recvfrom(s, 2048), 10)
    d = decode_datagram(data)
    assert isinstance(d, ControlDatagram) and isinstance(d.message, Status)
    return d.message


def bad_datagrams(human_port: int, robot_port: int) -> None:
    """Junk and a corrupted CONTROL to the human daemon; junk to the robot daemon
    from a port that is not the human daemon's (an unknown sender)."""
    good = encode_control(ControlDatagram(0x99, 1, StatusRequest()))
    corrupt = good[:-8] + bytes([good[-8] ^ 0xFF]) + good[-7:]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.sendto(b"junk, not hrc", ("127.0.0.1", human_port))
        s.sendto(corrupt, ("127.0.0.1", human_port))
        s.sendto(b"junk, not hrc", ("127.0.0.1", robot_port))


def check_ranked(counters: dict[str, Any]) -> None:
    """Non-zero before zero; within each, health, security, loss, the rest."""
    keys = [(is_zero(v), counter_class(k)) for k, v in counters.items()]
    assert keys == sorted(keys)


async def scenario(tmp: Path, capsys: pytest.CaptureFixture[str]) -> dict[str, Any]:
    hcfg, rcfg = configs(tmp)
    hport, rport = hcfg.network.bind_port, rcfg.network.bind_port
    hd = HumanDaemon(hcfg)
    ht = asyncio.create_task(hd.run())
    out: dict[str, Any] = {}
    try:
        await asyncio.wait_for(hd.ready.wait(), 30)
        rd = RobotDaemon(rcfg)
        rt = asyncio.create_task(rd.run())
        try:
            await asyncio.wait_for(rd.ready.wait(), 60)
            await async_wait_until(
                lambda: (
                    rd.receiver.counters["frames"] > 20
                    and all(hd.taps.counters()[f"tap_{t}_written"] > 0 for t in TAPS)
                    and all(rd.taps.counters()[f"tap_{t}_written"] > 0 for t in TAPS)
                ),
                what="FRAMEs through both daemons and every tap",
            )
            bad_datagrams(hport, rport)
            await async_wait_until(
                lambda: (
                    hd.status_counters().get("control_rx_bad_bad_trailer")
                    and rd.receiver.counters["drop_unknown_sender"]
                ),
                what="the bad datagrams counted",
            )
            out["human_one"] = await one_datagram(hport)
            out["human_before"] = hd.status_counters()
            out["human_json"] = await cli(
                human_cli.main, ["status", "--port", str(hport), "--json", "--timeout", "5"], capsys
            )
            out["human_flat"] = await cli(
                human_cli.main, ["status", "--port", str(hport), "--timeout", "5"], capsys
            )
            out["human_after"] = hd.status_counters()
            out["robot_one"] = await one_datagram(rport)
            out["robot_before"] = robot_counters(rd)
            out["robot_json"] = await cli(
                robot_cli.main, ["status", "--port", str(rport), "--json", "--timeout", "5"], capsys
            )
            out["robot_after"] = robot_counters(rd)
        finally:
            rd.stop()
            await asyncio.wait_for(rt, 30)
    finally:
        hd.stop()
        await asyncio.wait_for(ht, 30)
    return out


def sandwiched(got: dict[str, Any], before: dict[str, Any], after: dict[str, Any]) -> None:
    """The answer was taken between the two snapshots: its keys, and its counts of
    events (which only grow), lie between theirs."""
    assert set(before) <= set(got) <= set(after), (
        set(before) - set(got),
        set(got) - set(after),
    )
    for k, v in got.items():
        if k.startswith("tap_") and k.endswith(("_events", "_written")):
            assert before[k] <= v <= after[k], k


def test_status_of_both_daemons_with_every_tap_and_the_dashboard(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = asyncio.run(asyncio.wait_for(scenario(tmp_path, capsys), 240))

    # hrc-human: too many counters for one datagram, so parts, put back together.
    doc = out["human_json"]
    assert doc["complete"] is True and doc["missing_parts"] == [] and doc["parts"] >= 2
    c = doc["counters"]
    sandwiched(c, out["human_before"], out["human_after"])
    check_ranked(c)
    assert c["control_rx_bad_bad_magic"] >= 1 and c["control_rx_bad_bad_trailer"] >= 1
    for t in TAPS:  # every tap, with its drops, zeros included
        for k in ("events", "written", "dropped", "errors"):
            assert isinstance(c[f"tap_{t}_{k}"], int)
    for k in ("clients", "pushes", "dropped_clients", "poll_errors"):
        assert isinstance(c[f"dashboard_{k}"], int)
    assert any(v == 0 for v in c.values())  # zeros are shown with --json
    assert doc["counters_omitted"] == 0
    # The flat form: the same counters, in the same (ranked) order.
    flat = out["human_flat"]
    assert next(iter(flat)) == "uptime_s"
    assert set(flat) - {"uptime_s"} >= set(out["human_before"])
    check_ranked({k: v for k, v in flat.items() if k != "uptime_s"})

    # One datagram only (a v1.0 client): part 1, the bad datagrams in it, the rest counted.
    one = out["human_one"]
    assert one.part == 1 and one.parts >= 2
    assert one.counters["control_rx_bad_bad_trailer"] >= 1
    assert one.counters["counters_omitted"] == one.total - (len(one.counters) - 1) > 0

    # hrc-robot: its taps and its dashboard, loss and security first.
    doc = out["robot_json"]
    assert doc["complete"] is True and doc["counters_omitted"] == 0
    c = doc["counters"]
    servo = {k for k in c if k.startswith("servo.")}

    def steady(d: dict[str, Any]) -> dict[str, Any]:  # servo statistics come and go
        return {k: v for k, v in d.items() if not k.startswith("servo.")}

    sandwiched(steady(c), steady(out["robot_before"]), steady(out["robot_after"]))
    assert "servo.ticks" in servo
    check_ranked(c)
    for t in TAPS:
        for k in ("events", "written", "dropped", "errors"):
            assert isinstance(c[f"tap_{t}_{k}"], int)
        assert c[f"tap_{t}_written"] > 0
    for k in ("clients", "pushes", "dropped_clients", "poll_errors"):
        assert isinstance(c[f"dashboard.{k}"], int)
    assert c["dropped.drop_unknown_sender"] >= 1
    keys = list(c)
    assert keys.index("dropped.drop_unknown_sender") < keys.index("frames")
    assert c["security.mode"] == "INSECURE"
    one = out["robot_one"]
    assert one.counters["dropped.drop_unknown_sender"] >= 1  # in the first datagram
