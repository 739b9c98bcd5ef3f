"""Observers of MAC-trailed datagrams: capture tools verify with --key and, without
one, decode the clear-text body and say "unverified" (never skip); the daemons'
taps decode what their daemon already verified."""

from __future__ import annotations

import asyncio
import contextlib
import json
import socket
from pathlib import Path
from typing import Any

import pytest
from conftest import async_wait_until, free_port, stdout_lines, udp_bound
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from hrc.capture import LINKTYPE_RAW, CaptureRecord, PcapngWriter
from hrc.capture.ipv4 import UdpPacket, build_udp
from hrc.cli import robot as robot_cli
from hrc.cli import robot_taps  # noqa: F401 - registers capture-to-mcap on hrc-robot
from hrc.errors import DecodeError
from hrc.robot.frame_replay import ReplayStats, capture_frames
from hrc.security import generate_key_file, key_file_trailer
from hrc.taps.base import TapContext
from hrc.taps.capture import capture_to_mcap
from hrc.taps.mcap import McapLog
from hrc.wire import (
    CRC32,
    ControlDatagram,
    FrameDatagram,
    MacTrailer,
    Ping,
    encode_control,
    encode_frame,
)
from hrc.wire.observe import Check, decode_body, decode_observed

KEY = MacTrailer({1: bytes(range(32))}, 1)  # SPEC.md 4.2's published test-only key
OTHER = MacTrailer({1: bytes(32)}, 1)
FRAME = FrameDatagram(0x1234ABCD, 42, 1, 2, 3, 4, 5, (10, 20, 30, 40, 50))
CTRL = ControlDatagram(7, 3, Ping(id=1, t1_ns=2))


def key_file(tmp: Path, name: str = "hrc.key", kid: int = 1) -> Path:
    p = tmp / name
    generate_key_file(p, kid)
    return p


# ------------------------------------------------------------------ decode_observed


@pytest.mark.parametrize("dgram", [FRAME, CTRL], ids=["frame", "control"])
def test_each_trailer_kind_is_decoded_and_labelled(dgram: FrameDatagram | ControlDatagram) -> None:
    enc = encode_frame if isinstance(dgram, FrameDatagram) else encode_control
    crc, mac = enc(dgram, CRC32), enc(dgram, KEY)  # type: ignore[operator]
    assert decode_observed(crc).check is Check.CRC32
    assert decode_observed(crc, KEY).check is Check.CRC32  # CRC is always checkable
    seen = decode_observed(mac)
    assert seen.check is Check.UNVERIFIED and not seen.verified
    assert seen.datagram == dgram  # the body is clear text
    assert decode_observed(mac, KEY).check is Check.MAC
    with pytest.raises(DecodeError) as info:
        decode_observed(mac, OTHER)
    assert info.value.reason == "bad_trailer"
    with pytest.raises(DecodeError) as info:
        decode_observed(mac, MacTrailer({2: bytes(32)}, 2))
    assert info.value.reason == "unknown_key"
    bad_kind = bytearray(crc)
    bad_kind[5] = 7
    with pytest.raises(DecodeError) as info:
        decode_observed(bytes(bad_kind))
    assert info.value.reason == "bad_trailer_kind"
    assert decode_body(mac) == dgram


def test_a_corrupted_crc_datagram_still_fails_without_a_key() -> None:
    data = bytearray(encode_frame(FRAME))
    data[30] ^= 1
    with pytest.raises(DecodeError) as info:
        decode_observed(bytes(data))
    assert info.value.reason == "bad_trailer"


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=300))
def test_garbage_is_a_decode_error(data: bytes) -> None:
    with contextlib.suppress(DecodeError):  # anything else (a crash) fails the test
        decode_observed(data, KEY)


@settings(max_examples=200, deadline=None)
@given(st.sampled_from([0, 1]), st.integers(0, 123), st.integers(0, 7))
def test_every_bit_flip_of_a_mac_frame_fails_with_the_key(kind: int, pos: int, bit: int) -> None:
    data = bytearray(encode_frame(FRAME, KEY if kind else CRC32))
    data[pos] ^= 1 << bit
    with pytest.raises(DecodeError):
        decode_observed(bytes(data), KEY)


def test_every_truncation_fails() -> None:
    for data in (encode_frame(FRAME, KEY), encode_control(CTRL, KEY)):
        for n in range(len(data)):
            with pytest.raises(DecodeError):
                decode_observed(data[:n])


# ------------------------------------------------------------------ capture tools


def capture(path: Path, payloads: list[bytes], sport: int = 47700) -> Path:
    with PcapngWriter(path, (LINKTYPE_RAW,)) as w:
        for i, p in enumerate(payloads):
            pkt = build_udp(UdpPacket("127.0.0.1", sport, "127.0.0.1", 40000, p))
            w.write(CaptureRecord(1_000_000 * (i + 1), LINKTYPE_RAW, pkt))
    return path


def test_decode_udp_marks_mac_datagrams_unverified_or_verifies_them(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    kf = key_file(tmp_path)
    key = key_file_trailer(str(kf))
    cap = capture(tmp_path / "c.pcapng", [encode_frame(FRAME, key), encode_control(CTRL, key)])
    assert robot_cli.main(["decode-udp", str(cap)]) == 0
    rows = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert [r["check"] for r in rows] == ["unverified", "unverified"]
    assert rows[0]["seq"] == 42 and rows[0]["trailer_kind"] == 1 and rows[1]["type"] == "ping"
    assert robot_cli.main(["decode-udp", str(cap), "--key", str(kf)]) == 0
    rows = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert [r["check"] for r in rows] == ["mac", "mac"]
    other = key_file(tmp_path, "other.key")
    assert robot_cli.main(["decode-udp", str(cap), "--key", str(other)]) == 0
    rows = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert [(r["valid"], r["reason"]) for r in rows] == [(False, "bad_trailer")] * 2


def test_listen_with_a_key(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    kf = key_file(tmp_path)
    key = key_file_trailer(str(kf))
    port = free_port()

    async def scenario(trailer: Any) -> list[str]:
        task = asyncio.create_task(robot_cli._listen("127.0.0.1", port, None, trailer))
        await async_wait_until(lambda: udp_bound(port), what="listen to bind")
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
            tx.sendto(encode_frame(FRAME, key), ("127.0.0.1", port))
            tx.sendto(encode_frame(FRAME, OTHER), ("127.0.0.1", port))
        lines = await stdout_lines(capsys, 2)
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
        return lines

    rows = [json.loads(x) for x in asyncio.run(scenario(key))]
    assert [r.get("check", r.get("reason")) for r in rows] == ["mac", "bad_trailer"]
    rows = [json.loads(x) for x in asyncio.run(scenario(None))]
    assert [r["check"] for r in rows] == ["unverified", "unverified"]


def test_capture_frames_replays_mac_frames_and_counts_them(tmp_path: Path) -> None:
    frames = [
        encode_frame(FrameDatagram(9, i, 1, 2, 3, 4, 5, (1, 2, 3, 4, 5)), KEY) for i in range(5)
    ]
    cap = capture(tmp_path / "m.pcapng", frames)
    stats = ReplayStats()
    assert [p for _, p in capture_frames(cap, stats=stats)] == frames  # none skipped
    assert stats.unverified == 5
    stats = ReplayStats()
    assert [p for _, p in capture_frames(cap, key=KEY, stats=stats)] == frames
    assert stats.unverified == 0 and stats.bad_trailer == 0
    stats = ReplayStats()
    assert list(capture_frames(cap, key=OTHER, stats=stats)) == []
    assert stats.bad_trailer == 5


def read_mcap(path: Path) -> list[tuple[str, dict[str, Any]]]:
    with path.open("rb") as f:
        return [
            (ch.topic, json.loads(msg.data)) for _, ch, msg in make_reader(f).iter_messages()
        ]


def test_capture_to_mcap_with_and_without_a_key(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    kf = key_file(tmp_path)
    key = key_file_trailer(str(kf))
    cap = capture(tmp_path / "c.pcapng", [encode_frame(FRAME, key), encode_control(CTRL, key)])
    counts = capture_to_mcap(cap, tmp_path / "a.mcap")
    assert counts["unverified"] == 2 and counts["/hrc/frame"] == 1
    assert [t for t, _ in read_mcap(tmp_path / "a.mcap")] == ["/hrc/frame", "/hrc/control"]
    counts = capture_to_mcap(cap, tmp_path / "b.mcap", key)
    assert counts["mac_verified"] == 2 and counts["unverified"] == 0
    counts = capture_to_mcap(cap, tmp_path / "c.mcap", OTHER)
    assert counts["invalid_bad_trailer"] == 2 and counts["/hrc/frame"] == 0
    out = tmp_path / "d.mcap"
    assert robot_cli.main(["capture-to-mcap", str(cap), "-o", str(out)]) == 0
    assert "UNVERIFIED" in capsys.readouterr().err


def test_the_mcap_tap_logs_mac_frames_its_daemon_verified(tmp_path: Path) -> None:
    out = tmp_path / "tap.mcap"
    log = McapLog(out, TapContext(role="robot", name="t"), offset_ns=0)
    log.frame(10, encode_frame(FRAME, KEY))
    log.frame(20, encode_frame(FRAME, CRC32))
    log.close()
    msgs = read_mcap(out)
    assert [t for t, _ in msgs] == ["/hrc/frame", "/hrc/frame"]
    assert msgs[0][1] == msgs[1][1]


def test_the_zenoh_tap_republishes_mac_frames_unchanged() -> None:
    pytest.importorskip("zenoh")
    from hrc.taps import open_taps  # noqa: PLC0415
    from hrc.taps.config import TapsConfig  # noqa: PLC0415

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    taps = open_taps(
        TapsConfig(zenoh_listen=(f"tcp/127.0.0.1:{port}",)), TapContext(role="robot")
    )
    tap = taps.taps[0]
    try:
        taps.frame(1, encode_frame(FRAME, KEY))
    finally:
        taps.close()
    assert tap.counters["errors"] == 0 and tap.counters["written"] == 1
