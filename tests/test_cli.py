"""The command-line tools, run as a user runs them (in-process main() and as a subprocess)."""

from __future__ import annotations

import contextlib
import itertools
import json
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import async_wait_until, free_port, stdout_lines, udp_bound

from hrc.bench import framing
from hrc.capture import LINKTYPE_RAW, LINKTYPE_USER0, PcapWriter
from hrc.capture.ipv4 import UdpPacket, build_udp
from hrc.cli import human, robot
from hrc.glove.message import encode_burst
from hrc.wire import FrameDatagram, decode_frame, encode_frame

MSGS = [(1, 2, 3, 4, 5), (255, 0, 255, 0, 255), (9, 9, 9, 9, 9)]


def _glove_capture(path: Path) -> None:
    with PcapWriter(path, LINKTYPE_USER0) as w:
        t = 1_700_000_000_000_000_000
        for m in MSGS * 3:
            b = encode_burst(m)
            w.write((t + 1_000_000, b[:5]))
            w.write((t + 1_400_000, b[5:]))
            t += 11_500_000


def test_decode_glove_prints_one_json_line_per_frame(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cap = tmp_path / "glove.pcap"
    _glove_capture(cap)
    assert human.main(["decode-glove", str(cap)]) == 0
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert [x["pressure"] for x in lines] == [list(m) for m in MSGS * 3]
    # t is the capture time of the read that completed the frame.
    assert lines[0]["t"] == pytest.approx(1_700_000_000.0014)
    assert all(b["t"] > a["t"] for a, b in itertools.pairwise(lines))


def test_decode_glove_raw_dump_has_no_timing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    raw = tmp_path / "glove.bin"
    raw.write_bytes(b"".join(encode_burst(m) for m in MSGS * 2) + encode_burst((0, 0, 0, 0, 0)))
    assert human.main(["decode-glove", str(raw)]) == 0
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert [x["pressure"] for x in lines] == [list(m) for m in MSGS * 2] + [[0] * 5]
    assert {x["t"] for x in lines} == {None}


def test_decode_glove_on_the_sample_capture(
    samples_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert human.main(["decode-glove", str(samples_dir / "glove-clean.pcap")]) == 0
    assert len(capsys.readouterr().out.splitlines()) >= 590


def test_bad_file_is_a_clear_error_not_a_traceback(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.pcap"
    bad.write_bytes(b"\xd4\xc3\xb2\xa1" + b"\x00" * 5)
    assert human.main(["decode-glove", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("hrc-human: ") and "Traceback" not in err
    assert human.main(["decode-glove", str(tmp_path / "missing.pcap")]) == 2


def test_decode_udp(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    frame = FrameDatagram(7, 1, 10, 20, 30, 4, 5, (1, 2, 3, 4, 5))
    cap = tmp_path / "udp.pcap"
    with PcapWriter(cap, LINKTYPE_RAW) as w:
        w.write(
            (
                1_000,
                build_udp(UdpPacket("127.0.0.1", 40000, "127.0.0.1", 47700, encode_frame(frame))),
            )
        )
        w.write((2_000, build_udp(UdpPacket("127.0.0.1", 40000, "127.0.0.1", 47700, b"HRjunk"))))
    assert robot.main(["decode-udp", str(cap)]) == 0
    a, b = (json.loads(x) for x in capsys.readouterr().out.splitlines())
    assert a["kind"] == "frame" and a["session_id"] == 7 and a["pressures"]["pinky"] == 5
    assert a["dst"] == "127.0.0.1:47700"
    assert b["valid"] is False and b["reason"] == "bad_kind"


def test_bench_framing_runs_and_beats_the_baseline(tmp_path: Path) -> None:
    rows = framing.run(seconds=3, seed=2)
    ours = [r for r in rows if r.decoder == "hrc GloveFramer"]
    base = [r for r in rows if r.decoder == "thesis rfind(255)"]
    assert ours and base and len(ours) == len(base)
    assert all(r.false_frames == 0 for r in ours)
    assert all(o.recall > b.recall for o, b in zip(ours, base, strict=True))
    assert "throughput ratio" in framing.format_table(rows)
    data = json.loads(framing.to_json(rows, seconds=3))
    assert data["benchmark"] == "glove-framing" and len(data["rows"]) == len(rows)


@pytest.mark.slow
def test_demo_end_to_end_pty_glove_sim_hand_daemon_udp() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "hrc.cli.human", "demo", "--seconds", "2", "--every", "50"],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "demo: OK" in proc.stdout
    assert "0 sequence gaps, 0 undecodable, 0 with pressures the glove never sent" in proc.stdout


def test_listen_prints_datagrams(capsys: pytest.CaptureFixture[str]) -> None:
    import asyncio  # noqa: PLC0415
    import socket  # noqa: PLC0415

    port = free_port()
    frame = FrameDatagram(3, 9, 1, 2, 3, 4, 5, (5, 4, 3, 2, 1))

    async def scenario() -> list[str]:
        task = asyncio.create_task(robot._listen("127.0.0.1", port, None))
        await async_wait_until(lambda: udp_bound(port), what="listen to bind")
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        tx.sendto(encode_frame(frame), ("127.0.0.1", port))
        tx.close()
        lines = await stdout_lines(capsys, 1)
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
        return lines

    out = [json.loads(x) for x in asyncio.run(scenario())]
    assert out and out[0]["seq"] == 9
    assert decode_frame(encode_frame(frame)) == frame
