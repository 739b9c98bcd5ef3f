"""``hrc-human bench daemon``: glove read -> datagram sent, ours vs the thesis loop.

Both run as child processes against the same emulated glove (a real pty, in a
process of its own so that its timing is nobody's GIL's) and
the same subscriber on loopback, in the same run:

* **hrc**: ``hrc-human run`` with the glove on the pty and a simulated 100 Hz
  mocap source; the subscriber holds a lease and receives every pushed FRAME.
* **thesis**: the sequential request/response loop of the thesis
  (``hrc.bench.thesis_loop``): the subscriber sends ``'0'``, the loop waits for
  the next mocap frame, then reads the glove, then replies.

The glove script numbers its messages (unique pressures, no 255, so the thesis
decoder is not penalised for 255), so each received datagram is matched to the
message it carries and its latency measured from the moment the emulator wrote
that message (CLOCK_MONOTONIC is system-wide). CPU use is read from
``/proc/<pid>/stat`` over the measured window only (start-up excluded).
"""

from __future__ import annotations

import json
import os
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from hrc.bench.stats import summary
from hrc.glove.message import NOMINAL_PERIOD_S, Pressures
from hrc.wire import (
    ControlDatagram,
    FrameDatagram,
    Status,
    StatusRequest,
    Subscribe,
    decode_datagram,
    encode_control,
)


def counting_script(n: int) -> list[Pressures]:
    """Message k carries k in base 250 (no 255 anywhere)."""
    return [(k % 250, (k // 250) % 250, (k // 62500) % 250, 100, 100) for k in range(n)]


def message_index(p: tuple[int, ...]) -> int:
    """The k a counting-script message carries."""
    return p[0] + 250 * p[1] + 62500 * p[2]


@dataclass
class Result:
    name: str
    seconds: float
    messages_sent: int
    datagrams: int
    distinct_messages: int
    rate_hz: float
    latency_ms: dict[str, float]
    cpu_percent: float
    internal_latency_us: dict[str, float]


def _free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port: int = s.getsockname()[1]
    s.close()
    return port


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class _EmulatorProcess:
    """``hrc.bench.emulator_proc`` as a context manager: ``path``, then ``sent_at``."""

    def __init__(self, seconds: float, tmp: Path) -> None:
        self.seconds = seconds
        self.out = tmp / "sent.json"
        self.sent_at: dict[int, float] = {}

    def __enter__(self) -> _EmulatorProcess:
        self.proc = subprocess.Popen(  # noqa: S603 - our own interpreter and module
            [sys.executable, "-m", "hrc.bench.emulator_proc", str(self.seconds), str(self.out)],
            stdout=subprocess.PIPE,
            text=True,
        )
        assert self.proc.stdout is not None
        self.path = self.proc.stdout.readline().strip()
        if not self.path:
            raise RuntimeError("the glove emulator did not start")
        return self

    def __exit__(self, *exc: object) -> None:
        self.proc.send_signal(signal.SIGTERM)
        self.proc.wait(timeout=20)
        self.sent_at = {int(k): v for k, v in json.loads(self.out.read_text()).items()}


def _latencies(
    received: list[tuple[int, tuple[int, ...]]], sent_at: dict[int, float]
) -> tuple[list[float], int]:
    out = []
    seen = set()
    for t_ns, p in received:
        k = message_index(p)
        if k in sent_at and k not in seen:
            seen.add(k)
            out.append((t_ns / 1e9 - sent_at[k]) * 1e3)
    return out, len(seen)


def _config(path: Path, pty: str, port: int, mocap: str) -> None:
    path.write_text(
        f"""
[network]
bind_host = "127.0.0.1"
bind_port = {port}
allow = ["127.0.0.1/32"]

[glove]
kind = "serial"
port = "{pty}"

[mocap]
kind = "{mocap}"

[security]
insecure = true  # a local benchmark; hrc-human run needs a key or this said out loud
"""
    )


def run_hrc(seconds: float, mocap: str = "none", warmup_s: float = 2.0) -> Result:
    n = int((seconds + warmup_s + 10) / NOMINAL_PERIOD_S)
    with (
        tempfile.TemporaryDirectory() as tmp,
        _EmulatorProcess(n * NOMINAL_PERIOD_S, Path(tmp)) as emu,
    ):
        port = _free_udp_port()
        cfg = Path(tmp) / "bench.toml"
        _config(cfg, emu.path, port, mocap)
        proc = subprocess.Popen(  # noqa: S603 - our own interpreter and module
            [sys.executable, "-m", "hrc.cli.human", "run", "--config", str(cfg)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )
        sub = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sub.bind(("127.0.0.1", 0))
        sub.settimeout(0.2)
        daemon = ("127.0.0.1", port)
        seq = 0

        def control(msg: Any) -> None:
            nonlocal seq
            seq += 1
            sub.sendto(encode_control(ControlDatagram(0x0B0B0B0B, seq, msg)), daemon)

        received: list[tuple[int, tuple[int, ...]]] = []
        status: Status | None = None
        try:
            t_end = time.monotonic() + warmup_s + seconds
            t_measure = time.monotonic() + warmup_s
            cpu0 = None
            next_renew = 0.0
            while time.monotonic() < t_end:
                now = time.monotonic()
                if now >= next_renew:
                    control(Subscribe(lease_ms=3000, name="bench"))
                    next_renew = now + 1.0
                if cpu0 is None and now >= t_measure:
                    cpu0 = (_cpu_s(proc.pid), now)
                try:
                    data = sub.recv(2048)
                except TimeoutError:
                    continue
                t = time.monotonic_ns()
                d = decode_datagram(data)
                if isinstance(d, FrameDatagram) and t / 1e9 >= t_measure:
                    received.append((t, d.pressures))
            cpu1 = (_cpu_s(proc.pid), time.monotonic())
            control(StatusRequest())
            deadline = time.monotonic() + 2
            while status is None and time.monotonic() < deadline:
                try:
                    d = decode_datagram(sub.recv(4096))
                except TimeoutError:
                    continue
                if isinstance(d, ControlDatagram) and isinstance(d.message, Status):
                    status = d.message
        finally:
            proc.send_signal(signal.SIGTERM)
            _, err = proc.communicate(timeout=10)
            sub.close()
        if cpu0 is None:
            raise RuntimeError(f"hrc-human run did not stream: {err.decode()[-2000:]}")
    lat, distinct = _latencies(received, emu.sent_at)
    internal = {}
    if status is not None:
        internal = {
            k.removeprefix("send_latency_").removesuffix("_us"): float(v)
            for k, v in status.counters.items()
            if k.startswith("send_latency_") and isinstance(v, (int, float))
        }
    return Result(
        f"hrc-human (push, mocap {mocap})",
        seconds,
        len(emu.sent_at),
        len(received),
        distinct,
        len(received) / seconds,
        summary(lat),
        100 * (cpu1[0] - cpu0[0]) / (cpu1[1] - cpu0[1]),
        internal,
    )


def run_thesis(seconds: float, warmup_s: float = 2.0) -> Result:
    n = int((seconds + warmup_s + 10) / NOMINAL_PERIOD_S)
    reply = struct.Struct("<27f5B")
    with (
        tempfile.TemporaryDirectory() as tmp,
        _EmulatorProcess(n * NOMINAL_PERIOD_S, Path(tmp)) as emu,
    ):
        port = _free_udp_port()
        proc = subprocess.Popen(  # noqa: S603 - our own interpreter and module
            [sys.executable, "-m", "hrc.bench.thesis_loop", emu.path, str(port)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )
        robot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        robot.settimeout(1.0)
        received: list[tuple[int, tuple[int, ...]]] = []
        try:
            time.sleep(0.5)  # let it bind
            t_end = time.monotonic() + warmup_s + seconds
            t_measure = time.monotonic() + warmup_s
            cpu0 = None
            while time.monotonic() < t_end:
                if cpu0 is None and time.monotonic() >= t_measure:
                    cpu0 = (_cpu_s(proc.pid), time.monotonic())
                robot.sendto(b"0", ("127.0.0.1", port))
                try:
                    data = robot.recv(256)
                except TimeoutError:
                    continue
                t = time.monotonic_ns()
                if len(data) == reply.size and t / 1e9 >= t_measure:
                    received.append((t, reply.unpack(data)[27:]))
            cpu1 = (_cpu_s(proc.pid), time.monotonic())
        finally:
            robot.sendto(b"q", ("127.0.0.1", port))
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
            robot.close()
        if cpu0 is None:
            raise RuntimeError("the thesis loop did not answer")
    lat, distinct = _latencies(received, emu.sent_at)
    return Result(
        "thesis loop (request/response)",
        seconds,
        len(emu.sent_at),
        len(received),
        distinct,
        len(received) / seconds,
        summary(lat),
        100 * (cpu1[0] - cpu0[0]) / (cpu1[1] - cpu0[1]),
        {},
    )


def run(seconds: float = 20.0) -> list[Result]:
    """hrc-human without mocap (its own cost), with the simulated 100 Hz hand (the
    simulator runs inside the daemon, so its CPU counts too), and the thesis loop."""
    return [run_hrc(seconds, "none"), run_hrc(seconds, "sim"), run_thesis(seconds)]


def format_table(rows: list[Result]) -> str:
    head = (
        f"{'method':32} {'rate Hz':>8} {'msgs seen':>9} {'lat p50':>8} {'p99':>8} {'max':>8} (ms)"
        f" {'CPU %':>6}"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        la = r.latency_ms
        lines.append(
            f"{r.name:32} {r.rate_hz:8.1f} "
            f"{r.distinct_messages * NOMINAL_PERIOD_S / r.seconds:9.0%} "
            f"{la['p50']:8.2f} {la['p99']:8.2f} {la['max']:8.2f}      {r.cpu_percent:6.1f}"
        )
    for r in rows:
        if r.internal_latency_us:
            i = r.internal_latency_us
            lines.append(
                f"{r.name}: glove read -> datagram sent (in-daemon) p50 {i.get('p50', 0):.0f} us, "
                f"p99 {i.get('p99', 0):.0f} us, max {i.get('max', 0):.0f} us"
            )
    base = rows[-1]
    for r in rows[:-1]:
        if r.latency_ms["p50"] and base.latency_ms["p50"]:
            lines.append(
                f"thesis vs {r.name}: latency p50 "
                f"{base.latency_ms['p50'] / r.latency_ms['p50']:.1f}x, "
                f"p99 {base.latency_ms['p99'] / r.latency_ms['p99']:.1f}x, "
                f"max {base.latency_ms['max'] / r.latency_ms['max']:.1f}x; "
                f"messages {base.distinct_messages / max(1, r.distinct_messages):.2f}x"
            )
    return "\n".join(lines)


def to_json(rows: list[Result]) -> str:
    return json.dumps({"benchmark": "human-daemon", "rows": [asdict(r) for r in rows]}, indent=2)
