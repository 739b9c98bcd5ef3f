"""Tools that never trace back (issue 15): what an outside tester ran, each as a test.

A NaN in a status CONTROL, captures taken with tshark on Ethernet / cooked / loopback
links, a capture with no hrc datagram, --key and CRC-only datagrams, --capture x.pcap,
TOML nested 500 deep, ports out of range or in use, a capture cut by a full disk, and
the run_main backstop. Every CLI run is in-process (main([...])) with stderr captured.
"""

from __future__ import annotations

import argparse
import asyncio
import errno
import json
import math
import socket
import struct
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import msgpack
import pytest
from conftest import async_wait_until, free_port, udp_bound

from hrc.capture import (
    LINKTYPE_RAW,
    LINKTYPE_USER0,
    CaptureRecord,
    PcapngWriter,
    PcapWriter,
    open_capture,
)
from hrc.capture.ipv4 import UdpPacket, build_udp
from hrc.capture.linktype import (
    LINKTYPE_ETHERNET,
    LINKTYPE_LINUX_SLL,
    LINKTYPE_LINUX_SLL2,
    LINKTYPE_LOOP,
    LINKTYPE_NULL,
)
from hrc.cli import human, robot
from hrc.cli.common import EXIT_INTERNAL, base_parser, port, port_or_zero, run_main
from hrc.errors import ConfigError, HrcError, NothingFoundError
from hrc.glove.message import encode_burst
from hrc.human.session_capture import SessionCapture
from hrc.security import generate_key_file, key_file_trailer
from hrc.settings import parse_toml
from hrc.wire import FrameDatagram, encode_frame
from hrc.wire.vectors import control_raw

Main = Callable[[Sequence[str] | None], int]


def run(main: Main, argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    """``main(argv)``'s exit status (argparse's SystemExit too), stdout, stderr."""
    try:
        rc = main(argv)
    except SystemExit as exc:
        rc = exc.code if isinstance(exc.code, int) else 2
    out, err = capsys.readouterr()
    assert "Traceback" not in err, err
    return rc, out, err


def one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


def frame(seq: int, trailer: Any = None) -> bytes:
    f = FrameDatagram(0x51, seq, 10, 20, 30, 4, seq, (1, 2, 3, 4, 5))
    return encode_frame(f) if trailer is None else encode_frame(f, trailer)


def ipv4(payload: bytes, sport: int = 40000, dport: int = 47700) -> bytes:
    return build_udp(UdpPacket("127.0.0.1", sport, "127.0.0.1", dport, payload))


def write_capture(path: Path, packets: list[bytes], linktype: int = LINKTYPE_RAW) -> Path:
    if path.suffix == ".pcap":
        with PcapWriter(path, linktype) as w:
            for i, p in enumerate(packets):
                w.write(CaptureRecord(1_000_000_000 + i * 1000, linktype, p))
    else:
        with PcapngWriter(path, (linktype,)) as w:
            for i, p in enumerate(packets):
                w.write(CaptureRecord(1_000_000_000 + i * 1000, linktype, p))
    return path


def rows(out: str) -> list[dict[str, Any]]:
    return [json.loads(x) for x in out.splitlines()]


# ------------------------------------------------------------------ NaN in a status CONTROL


def nan_status() -> bytes:
    body = msgpack.packb({"type": "status", "uptime_s": 1.0, "counters": {"rate": math.nan}})
    return control_raw(body)


def test_decode_udp_shows_a_nan_counter_as_one_invalid_line_and_goes_on(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cap = write_capture(
        tmp_path / "nan.pcapng", [ipv4(frame(1)), ipv4(nan_status()), ipv4(frame(2))]
    )
    rc, out, err = run(robot.main, ["decode-udp", str(cap)], capsys)
    assert rc == 0 and err == ""
    a, b, c = rows(out)
    assert a["seq"] == 1 and c["seq"] == 2  # the rest of the file is decoded
    assert (b["valid"], b["reason"]) == (False, "bad_field")
    assert "finite" in b["detail"] and b["authenticated"] is False


def test_listen_prints_a_nan_counter_as_one_line_no_traceback(
    capsys: pytest.CaptureFixture[str], caplog: pytest.LogCaptureFixture
) -> None:
    p = free_port()
    seen: list[str] = []

    def lines() -> int:
        seen.extend(capsys.readouterr().out.splitlines())
        return len(seen)

    async def scenario() -> None:
        task = asyncio.create_task(robot._listen("127.0.0.1", p, None))
        await async_wait_until(lambda: udp_bound(p), what="listen bound")
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
            tx.sendto(nan_status(), ("127.0.0.1", p))
            tx.sendto(frame(3), ("127.0.0.1", p))
        await async_wait_until(lambda: lines() >= 2, what="two lines printed")
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task

    asyncio.run(scenario())
    first, second = (json.loads(x) for x in seen)
    assert (first["valid"], first["reason"]) == (False, "bad_field")
    assert second["seq"] == 3
    assert not [r for r in caplog.records if r.exc_info], "an exception escaped to asyncio"


# ------------------------------------------------------------------ link types


def eth(ip: bytes, ethertype: int = 0x0800, vlan: bool = False) -> bytes:
    tag = struct.pack("!HH", 0x8100, 7) if vlan else b""
    return b"\0" * 12 + tag + struct.pack("!H", ethertype) + ip


def ipv6(payload: bytes) -> bytes:
    udp = struct.pack("!HHHH", 40000, 47700, 8 + len(payload), 0) + payload
    return (
        struct.pack("!IHBB", 6 << 28, len(udp), 17, 64)
        + bytes(15)
        + b"\1"
        + bytes(15)
        + b"\1"
        + udp
    )


LINKS: dict[str, tuple[int, Callable[[bytes], bytes], str]] = {
    "ethernet (tshark -i lo)": (LINKTYPE_ETHERNET, lambda d: eth(ipv4(d)), "127.0.0.1:40000"),
    "ethernet 802.1Q": (LINKTYPE_ETHERNET, lambda d: eth(ipv4(d), vlan=True), "127.0.0.1:40000"),
    "ethernet ipv6": (LINKTYPE_ETHERNET, lambda d: eth(ipv6(d), 0x86DD), "[::1]:40000"),
    "linux cooked v1": (
        LINKTYPE_LINUX_SLL,
        lambda d: struct.pack("!HHH8sH", 0, 772, 6, bytes(8), 0x0800) + ipv4(d),
        "127.0.0.1:40000",
    ),
    "linux cooked v2": (
        LINKTYPE_LINUX_SLL2,
        lambda d: struct.pack("!HHIHBB8s", 0x86DD, 0, 1, 772, 0, 6, bytes(8)) + ipv6(d),
        "[::1]:40000",
    ),
    "bsd null": (LINKTYPE_NULL, lambda d: struct.pack("<I", 2) + ipv4(d), "127.0.0.1:40000"),
    "openbsd loop": (LINKTYPE_LOOP, lambda d: struct.pack(">I", 24) + ipv6(d), "[::1]:40000"),
    "raw ipv6": (LINKTYPE_RAW, ipv6, "[::1]:40000"),
}


@pytest.mark.parametrize("ext", [".pcap", ".pcapng"])
@pytest.mark.parametrize("name", sorted(LINKS))
def test_decode_udp_reads_the_captures_users_make(
    name: str, ext: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    linktype, wrap, src = LINKS[name]
    cap = write_capture(tmp_path / f"c{ext}", [wrap(frame(1)), wrap(frame(2))], linktype)
    rc, out, err = run(robot.main, ["decode-udp", str(cap)], capsys)
    assert (rc, err) == (0, "")
    got = rows(out)
    assert [r["seq"] for r in got] == [1, 2] and all(r["valid"] for r in got)
    assert got[0]["src"] == src


def test_a_capture_without_hrc_datagrams_says_so_and_exits_1(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    dns = ipv4(b"\x12\x34\x01\x00" + bytes(8), 53000, 53)
    arp = b"\xff" * 6 + b"\0" * 6 + b"\x08\x06" + bytes(28)
    frag = bytearray(eth(ipv4(frame(1))))
    frag[14 + 6 : 14 + 8] = b"\x20\x00"  # more fragments: not reassembled
    cap = write_capture(tmp_path / "lo.pcap", [eth(dns), arp, bytes(frag)], LINKTYPE_ETHERNET)
    rc, out, err = run(robot.main, ["decode-udp", str(cap)], capsys)
    assert rc == 1
    assert rows(out)[0]["reason"] == "bad_magic"  # the DNS datagram: one line, not hidden
    assert err.strip().splitlines() == [
        "hrc-robot: 1 IP fragments skipped (not reassembled)",
        (
            f"hrc-robot: no hrc datagrams in {cap} (3 packets read, link types ethernet 3;"
            " skipped: fragment 1, not_ip 1)"
        ),
    ]
    empty = write_capture(tmp_path / "empty.pcapng", [], LINKTYPE_ETHERNET)
    rc, out, err = run(robot.main, ["decode-udp", str(empty), "--port", "9"], capsys)
    assert rc == 1 and out == ""
    assert "no hrc datagrams to or from port 9" in one_line(err) and "0 packets read" in err


def test_fragments_are_counted_beside_the_datagrams(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    first = bytearray(ipv4(frame(1)))
    first[6:8] = b"\x20\x00"  # the first piece of a fragmented datagram
    cap = write_capture(tmp_path / "f.pcapng", [bytes(first), ipv4(frame(2))])
    rc, out, err = run(robot.main, ["decode-udp", str(cap)], capsys)
    assert rc == 0 and [r["seq"] for r in rows(out)] == [2]
    assert one_line(err) == "hrc-robot: 1 IP fragments skipped (not reassembled)"


def test_a_glove_only_session_capture_has_no_datagrams(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cap = write_capture(tmp_path / "g.pcapng", [encode_burst((1, 2, 3, 4, 5))], LINKTYPE_USER0)
    rc, _, err = run(robot.main, ["decode-udp", str(cap)], capsys)
    assert rc == 1 and "link types glove 1)" in one_line(err)


# ------------------------------------------------------------------ --key and CRC-only


def test_with_a_key_a_crc_only_datagram_is_not_valid(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    kf = tmp_path / "hrc.key"
    generate_key_file(kf, 1)
    key = key_file_trailer(str(kf))
    cap = write_capture(tmp_path / "k.pcapng", [ipv4(frame(1)), ipv4(frame(2, key))])
    rc, out, _ = run(robot.main, ["decode-udp", str(cap), "--key", str(kf)], capsys)
    crc, mac = rows(out)
    assert rc == 0
    assert (crc["valid"], crc["reason"], crc["authenticated"]) == (
        False,
        "not_authenticated",
        False,
    )
    assert crc["check"] == "crc32" and crc["seq"] == 1  # still shown, decoded
    assert (mac["valid"], mac["authenticated"], mac["check"]) == (True, True, "mac")
    rc, out, _ = run(robot.main, ["decode-udp", str(cap)], capsys)
    crc, mac = rows(out)
    assert (crc["valid"], crc["authenticated"], crc["check"]) == (True, False, "crc32")
    assert (mac["valid"], mac["authenticated"], mac["check"]) == (True, False, "unverified")
    assert "reason" not in crc and "reason" not in mac


def test_listen_with_a_key_marks_crc_only_datagrams_the_same(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    kf = tmp_path / "hrc.key"
    generate_key_file(kf, 1)
    key = key_file_trailer(str(kf))
    p = free_port()
    seen: list[str] = []

    def lines() -> int:
        seen.extend(capsys.readouterr().out.splitlines())
        return len(seen)

    async def scenario() -> None:
        task = asyncio.create_task(robot._listen("127.0.0.1", p, None, key))
        await async_wait_until(lambda: udp_bound(p), what="listen bound")
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
            tx.sendto(frame(1), ("127.0.0.1", p))
            tx.sendto(frame(2, key), ("127.0.0.1", p))
        await async_wait_until(lambda: lines() >= 2, what="two lines printed")
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task

    asyncio.run(scenario())
    got = sorted((json.loads(x) for x in seen), key=lambda r: r["seq"])
    assert [(r["valid"], r["authenticated"]) for r in got] == [(False, False), (True, True)]
    assert got[0]["reason"] == "not_authenticated"


# ------------------------------------------------------------------ --capture naming


@pytest.mark.parametrize("name", ["x.pcap", "x.PCAP", "x.cap", "x", "x.pcapng.tmp"])
def test_session_capture_names_that_do_not_say_pcapng_are_refused_before_start(
    name: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    target = tmp_path / name
    rc, _, err = run(
        human.main, ["run", "--config", "daemons/human-sim.toml", "--capture", str(target)], capsys
    )
    assert rc == 2 and "argument --capture" in err.strip().splitlines()[-1]
    assert ".pcapng" in err
    with pytest.raises(ConfigError, match=r"\.pcapng"):
        SessionCapture(target)
    assert not target.exists()  # refused before anything was opened


def test_pcap_is_refused_because_a_session_has_several_link_types(tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as info:
        SessionCapture(tmp_path / "s.pcap")
    assert "classic pcap holds one link type" in str(info.value)
    assert "101, 147, 148, 149" in str(info.value)


def test_pcapng_and_devices_are_written_as_pcapng(tmp_path: Path) -> None:
    cap = SessionCapture(tmp_path / "s.pcapng")
    cap.glove_read(1, b"\xff\x01")
    cap.close()
    assert (tmp_path / "s.pcapng").read_bytes()[:4] == b"\x0a\x0d\x0d\x0a"
    with open_capture(tmp_path / "s.pcapng") as r:
        assert [x.data for x in r] == [b"\xff\x01"]
    SessionCapture("/dev/null").close()  # a device has no extension to go by: pcapng


# ------------------------------------------------------------------ deep TOML


def deep_toml(path: Path, depth: int = 600) -> Path:
    path.write_text("a = " + "[" * depth + "1" + "]" * depth + "\n", encoding="utf-8")
    return path


@pytest.mark.parametrize("main", [human.main, robot.main], ids=["hrc-human", "hrc-robot"])
@pytest.mark.parametrize("depth", [500, 5000])
def test_check_config_on_deeply_nested_toml_is_one_config_error(
    main: Main, depth: int, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    deep = deep_toml(tmp_path / "deep.toml", depth)
    rc, _, err = run(main, ["check-config", "--config", str(deep)], capsys)
    assert rc not in (0, EXIT_INTERNAL)
    assert f"{deep}: not valid TOML: arrays or inline tables nested too deep" in err


def test_inline_tables_nested_deep_are_a_config_error_too() -> None:
    with pytest.raises(ConfigError, match="nested too deep") as info:
        parse_toml("t = " + "{x = " * 600 + "1" + "}" * 600, source="f.toml")
    assert info.value.source == "f.toml"


# ------------------------------------------------------------------ ports


def port_actions() -> list[tuple[str, str, argparse.Action]]:
    found = []
    for prog, parser in (("hrc-human", human.build_parser()), ("hrc-robot", robot.build_parser())):
        stack: list[tuple[str, argparse.ArgumentParser]] = [("", parser)]
        while stack:
            name, p = stack.pop()
            for a in p._actions:
                if isinstance(a, argparse._SubParsersAction):
                    stack.extend((f"{name} {n}".strip(), sp) for n, sp in a.choices.items())
                elif any(o.endswith("port") for o in a.option_strings):
                    found.append((prog, name, a))
    return found


def test_every_port_option_uses_the_shared_port_type() -> None:
    found = port_actions()
    assert len(found) >= 7  # listen, decode-udp, sim-arm, status x2, run --arm-port, record
    bad = [(p, n, a.option_strings) for p, n, a in found if a.type not in (port, port_or_zero)]
    assert bad == []


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["sim-arm", "--port", "99999"], "port 99999 is not in 0..65535"),
        (["listen", "--port", "99999"], "port 99999 is not in 1..65535"),
        (["listen", "--port", "0"], "port 0 is not in 1..65535"),
        (["listen", "--port", "http"], "not a port number: 'http'"),
        (["decode-udp", "x.pcap", "--port", "70000"], "port 70000 is not in 0..65535"),
        (["status", "--port", "-1"], "port -1 is not in 1..65535"),
        (["run", "--config", "c.toml", "--arm-port", "65536"], "is not in 1..65535"),
        (["sim-arm", "--report-ports", "1,2,99999"], "port 99999 is not in 0..65535"),
    ],
)
def test_ports_out_of_range_are_usage_errors(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    rc, _, err = run(robot.main, argv, capsys)
    assert rc == 2 and message in err.strip().splitlines()[-1]


def test_human_status_port_out_of_range(capsys: pytest.CaptureFixture[str]) -> None:
    rc, _, err = run(human.main, ["status", "--port", "99999"], capsys)
    assert rc == 2 and "port 99999 is not in 1..65535" in err


def test_listen_on_a_port_in_use_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as held:
        held.bind(("127.0.0.1", 0))
        p = held.getsockname()[1]
        rc, _, err = run(robot.main, ["listen", "--port", str(p), "--seconds", "5"], capsys)
    assert rc == 2
    assert one_line(err) == f"hrc-robot: cannot bind UDP 127.0.0.1:{p}: Address already in use"


def test_sim_arm_on_a_port_in_use_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as held:
        held.bind(("127.0.0.1", 0))
        held.listen()
        p = held.getsockname()[1]
        argv = ["sim-arm", "--port", str(p), "--report-ports", "0,0,0", "--seconds", "5"]
        rc, _, err = run(robot.main, argv, capsys)
    assert rc == 2
    assert one_line(err).startswith("hrc-robot: cannot listen on 127.0.0.1")
    assert "address already in use" in err.lower()


# ------------------------------------------------------------------ a capture cut by a full disk


def records_end(data: bytes, fmt: str) -> list[int]:
    """Offsets where each record (pcap) or block (pcapng) ends."""
    ends, off = [], 24 if fmt == "pcap" else 0
    while off < len(data):
        if fmt == "pcap":
            (caplen,) = struct.unpack_from("<I", data, off + 8)
            off += 16 + caplen
        else:
            (total,) = struct.unpack_from("<I", data, off + 4)
            off += total
        ends.append(off)
    return ends


@pytest.mark.parametrize("fmt", ["pcap", "pcapng"])
def test_decode_udp_on_a_capture_cut_at_every_offset_of_its_last_record(
    fmt: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    full = write_capture(tmp_path / f"full.{fmt}", [ipv4(frame(s)) for s in (1, 2, 3)])
    data = full.read_bytes()
    ends = records_end(data, fmt)
    start = ends[-2]  # the last record is data[start:]
    cut_file = tmp_path / f"cut.{fmt}"
    for cut in range(start, len(data) + 1):
        cut_file.write_bytes(data[:cut])
        rc, out, err = run(robot.main, ["decode-udp", str(cut_file)], capsys)
        assert rc == 0, (cut, err)
        whole = cut == len(data)
        assert [r["seq"] for r in rows(out)] == ([1, 2, 3] if whole else [1, 2]), cut
        if cut in (start, len(data)):
            assert err == "", cut  # ends on a record boundary: nothing to warn about
        else:
            line = one_line(err)
            assert line.startswith(f"hrc-robot: warning: {cut_file}: truncated_"), line
            assert "the capture ends mid-record" in line


def test_capture_to_mcap_and_decode_glove_warn_on_a_cut_capture(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cap = tmp_path / "s.pcapng"
    with PcapngWriter(cap, (LINKTYPE_USER0, LINKTYPE_RAW)) as w:
        t = 1_700_000_000_000_000_000
        for k in range(6):
            w.write(
                CaptureRecord(t + k * 11_500_000, LINKTYPE_USER0, encode_burst((k, 1, 2, 3, 4)))
            )
            w.write(CaptureRecord(t + k * 11_500_000 + 10, LINKTYPE_RAW, ipv4(frame(k + 1))))
    cut = tmp_path / "cut.pcapng"
    cut.write_bytes(cap.read_bytes()[:-7])
    rc, out, err = run(
        robot.main, ["capture-to-mcap", str(cut), "-o", str(tmp_path / "o.mcap")], capsys
    )
    assert rc == 0 and "/hrc/frame 5" in out and "/hrc/glove 6" in out
    assert "hrc-robot: warning:" in err and "truncated_block" in err
    rc, out, err = run(human.main, ["decode-glove", str(cut)], capsys)
    assert rc == 0 and len(out.splitlines()) == 6
    assert one_line(err).startswith(f"hrc-human: warning: {cut}: truncated_block")


def test_decode_glove_with_nothing_to_decode_exits_1(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    empty = tmp_path / "empty.bin"
    empty.write_bytes(b"")
    rc, out, err = run(human.main, ["decode-glove", str(empty)], capsys)
    assert (rc, out) == (1, "") and one_line(err) == f"hrc-human: no glove frames in {empty}"
    udp_only = write_capture(tmp_path / "u.pcapng", [ipv4(frame(1))])
    rc, _, err = run(human.main, ["decode-glove", str(udp_only)], capsys)
    assert rc == 1 and "has no link type 147 records" in one_line(err)


# ------------------------------------------------------------------ the run_main backstop


DEBUG_HINT = "(run with HRC_DEBUG=1 for the traceback)"


class _RefusedError(HrcError):
    exit_code = 78


def backstop(exc: BaseException) -> tuple[argparse.ArgumentParser, list[str]]:
    p = base_parser("hrc-test", "raises")

    def func(args: argparse.Namespace) -> int:
        raise exc

    p.set_defaults(func=func)
    return p, []


@pytest.mark.parametrize(
    ("exc", "rc", "line"),
    [
        (
            RuntimeError("boom"),
            70,
            f"hrc-test: internal error: RuntimeError: boom {DEBUG_HINT}",
        ),
        (
            RecursionError("deep"),
            70,
            f"hrc-test: internal error: RecursionError: deep {DEBUG_HINT}",
        ),
        (ConfigError("bad", source="f.toml", key="a.b"), 2, "hrc-test: f.toml: a.b: bad"),
        (NothingFoundError("nothing in x"), 1, "hrc-test: nothing in x"),
        (_RefusedError("refusing"), 78, "hrc-test: refusing"),
        (
            OSError(errno.ENOENT, "No such file or directory", "x.pcap"),
            2,
            "hrc-test: x.pcap: No such file or directory",
        ),
        (
            ValueError("speed must be positive\n(got -1)"),
            2,
            "hrc-test: speed must be positive (got -1)",
        ),
        (KeyboardInterrupt(), 130, ""),
        (BrokenPipeError(errno.EPIPE, "Broken pipe"), 0, ""),
    ],
)
def test_run_main_ends_every_failure_in_one_line_and_its_exit_status(
    exc: BaseException,
    rc: int,
    line: str,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.delenv("HRC_DEBUG", raising=False)
    parser, argv = backstop(exc)
    assert run_main("hrc-test", parser, argv) == rc
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert (one_line(err) if line else err) == line


def test_hrc_debug_shows_the_traceback_of_an_internal_error(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("HRC_DEBUG", "1")
    parser, argv = backstop(ZeroDivisionError("division by zero"))
    assert run_main("hrc-test", parser, argv) == EXIT_INTERNAL
    err = capsys.readouterr().err
    assert "Traceback" in err and "ZeroDivisionError" in err
    assert err.strip().splitlines()[-1].startswith("hrc-test: internal error: ZeroDivisionError")
