"""``hrc-robot fuzz``: mutational fuzzing of every parser that takes outside input.

Each target is a parser with a seed corpus of valid inputs and the one error type
it may raise on bad input (``DecodeError`` for codecs and captures,
``ConfigError`` for text formats). The fuzzer mutates corpus entries (bit flips,
byte sets, interesting values, inserts, deletes, truncation, splices, repeats)
and runs the target; anything else escaping the target is a crash: its input is
saved (``--crashes DIR``) and the run fails. The same code runs for seconds in
the tests (tests/test_fuzz_targets.py) and for minutes as a benchmark-style
command (``hrc-robot fuzz --minutes N``). Deterministic in ``seed``.

No coverage feedback: the mutations start from valid inputs so they reach deep
checks (a CRC-valid CONTROL with a hostile msgpack body; a pcapng with a broken
option), and the hypothesis tests cover structure. atheris is not required.
"""

from __future__ import annotations

import io
import json
import random
import tempfile
import time
import traceback
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import msgpack
import numpy as np

from hrc.capture import (
    CaptureRecord,
    PcapngReader,
    PcapngWriter,
    PcapReader,
    PcapWriter,
    open_capture,
)
from hrc.capture.demux import PACKET_LINKTYPES, UdpDemux, udp_from_link
from hrc.capture.ipv4 import UdpPacket, build_udp
from hrc.capture.linktype import (
    LINKTYPE_ETHERNET,
    LINKTYPE_LINUX_SLL,
    LINKTYPE_LINUX_SLL2,
    LINKTYPE_NULL,
    LINKTYPE_RAW,
    LINKTYPE_USER0,
)
from hrc.errors import CaptureError, ConfigError, DecodeError
from hrc.glove.framer import GloveFramer
from hrc.glove.message import encode_burst
from hrc.robot.receiver import FrameReceiver
from hrc.security.keyfile import parse_key_text
from hrc.security.replay import ReplayGuard
from hrc.wire import (
    ControlDatagram,
    ControlMessage,
    FrameDatagram,
    Hello,
    MacTrailer,
    Ping,
    Status,
    Subscribe,
    decode_datagram,
    encode_control,
    encode_frame,
)
from hrc.wire.vectors import control_raw

_INTERESTING = (0, 1, 0x7F, 0x80, 0xFF, 0xC1, 0xDC, 0xDD, 0xDE, 0xDF, 0xC4, 0xD9, 0x90, 0x80)


@dataclass
class Target:
    """``run(data)`` may raise only ``allowed``; anything else is a crash."""

    name: str
    run: Callable[[bytes], None]
    seeds: list[bytes]
    allowed: tuple[type[BaseException], ...]
    max_len: int = 4096


@dataclass
class TargetReport:
    name: str
    execs: int = 0
    accepted: int = 0
    rejected: Counter[str] = field(default_factory=Counter)
    crashes: list[dict[str, str]] = field(default_factory=list)
    seconds: float = 0.0

    def as_dict(self) -> dict[str, Any]:
        return {
            "execs": self.execs,
            "execs_per_s": round(self.execs / self.seconds, 1) if self.seconds else 0.0,
            "accepted": self.accepted,
            "rejected": dict(self.rejected.most_common()),
            "crashes": self.crashes,
        }


# -- mutation ---------------------------------------------------------------------


def mutate(rng: random.Random, data: bytes, corpus: Sequence[bytes], max_len: int) -> bytes:
    """One to four random edits of ``data``."""
    buf = bytearray(data)
    for _ in range(rng.randint(1, 4)):
        op = rng.randrange(9)
        n = len(buf)
        if op == 0 and n:
            buf[rng.randrange(n)] ^= 1 << rng.randrange(8)
        elif op == 1 and n:
            buf[rng.randrange(n)] = rng.randrange(256)
        elif op == 2 and n:
            buf[rng.randrange(n)] = rng.choice(_INTERESTING)
        elif op == 3:
            at = rng.randint(0, n)
            buf[at:at] = rng.randbytes(rng.randint(1, 16))
        elif op == 4 and n:
            at = rng.randrange(n)
            del buf[at : at + rng.randint(1, 16)]
        elif op == 5 and n:
            del buf[rng.randrange(n) :]
        elif op == 6 and corpus:  # splice another input in
            other = rng.choice(corpus)
            if other:
                a = rng.randrange(len(other))
                at = rng.randint(0, n)
                buf[at:at] = other[a : a + rng.randint(1, 64)]
        elif op == 7 and n:  # repeat a chunk (deep nesting, long runs): up to ~256 bytes
            a = rng.randrange(n)
            chunk = buf[a : a + rng.randint(1, 8)]
            buf[a:a] = chunk * rng.randint(2, max(2, 256 // len(chunk)))
        elif op == 8 and n >= 4:  # a little-endian length/count field set to an extreme
            at = rng.randrange(n - 3)
            buf[at : at + 4] = rng.choice((0, 1, 0x7FFFFFFF, 0xFFFFFFFF)).to_bytes(4, "little")
    return bytes(buf[:max_len])


# -- targets ----------------------------------------------------------------------


def _frame(seq: int = 1) -> bytes:
    return encode_frame(
        FrameDatagram(
            session_id=0x1234,
            seq=seq,
            t_send_ns=3,
            t_glove_ns=2,
            t_mocap_ns=1,
            mocap_frame=9,
            glove_counter=seq,
            pressures=(0, 64, 128, 255, 10),
            positions=tuple(float(i) for i in range(15)),
        )
    )


def _controls() -> list[bytes]:
    msgs: list[ControlMessage] = [
        Subscribe(lease_ms=3000, name="hrc-robot"),
        Hello(software="hrc", markers=("thumb", "index")),
        Ping(id=1, t1_ns=123),
        Status(uptime_s=1.5, counters={"a": 1, "b": 2.5, "c": "x", "d": True}),
    ]
    return [encode_control(ControlDatagram(7, k + 1, m)) for k, m in enumerate(msgs)]


def _datagram(data: bytes) -> None:
    decode_datagram(data)


# A fixed, test-only key: the MAC paths (SPEC.md 4.2) are fuzzed like the CRC ones.
_FUZZ_MAC: Final = MacTrailer({1: bytes(range(32)), 2: bytes(32)}, 1)


def _mac_seeds() -> list[bytes]:
    frame = FrameDatagram(0x1234, 1, 3, 2, 1, 9, 1, (0, 64, 128, 255, 10))
    ctrl = ControlDatagram(7, 1, Subscribe(lease_ms=3000, name="hrc-robot"))
    return [encode_frame(frame, _FUZZ_MAC), encode_control(ctrl, _FUZZ_MAC)]


def _mac_datagram(data: bytes) -> None:
    # The robot's whole receive path: MAC check, then the replay window, then sequencing.
    rx = FrameReceiver(("127.0.0.1", 47700), trailer=_FUZZ_MAC, replay=ReplayGuard(64, 4))
    for _ in range(2):  # the second time it is a replay (or still garbage)
        rx.receive(data, ("127.0.0.1", 47700), 0)
    decode_datagram(data, _FUZZ_MAC)


def _key_file(data: bytes) -> None:
    parse_key_text(data.decode("utf-8", "replace"))


def _control_body(body: bytes) -> None:
    # A correctly sealed CONTROL around the mutated body: the fuzz reaches msgpack.
    decode_datagram(control_raw(body))


def _framer(data: bytes) -> None:
    framer = GloveFramer()
    # The first byte picks the chunking, so the same bytes arrive split differently.
    step = 1 + (data[0] % 13) if data else 1
    t = 0.0
    for i in range(0, len(data), step):
        for f in framer.feed(data[i : i + step], t if step % 2 else None):
            if len(f.pressures) != 5 or not all(0 <= p <= 255 for p in f.pressures):
                raise AssertionError(f"framer emitted an impossible frame {f}")
        t += 0.004


def _capture(reader: type[PcapReader] | type[PcapngReader]) -> Callable[[bytes], None]:
    def run(data: bytes) -> None:
        for _ in reader(io.BytesIO(data)):
            pass

    return run


def _capture_seeds() -> tuple[bytes, bytes]:
    glove = CaptureRecord(
        t_ns=1_000_000_123, data=encode_burst((1, 2, 3, 255, 5)) * 2, linktype=LINKTYPE_USER0
    )
    udp = CaptureRecord(t_ns=1_004_000_000, data=_frame(), linktype=LINKTYPE_RAW)
    a = io.BytesIO()
    pw = PcapWriter(a, LINKTYPE_USER0)
    pw.write(glove)
    pw.write(CaptureRecord(t_ns=1_008_000_000, data=b"\xff" * 12, linktype=LINKTYPE_USER0))
    b = io.BytesIO()
    nw = PcapngWriter(b, (LINKTYPE_USER0, LINKTYPE_RAW))
    nw.write(glove)
    nw.write(udp)
    return a.getvalue(), b.getvalue()


# -- captures read the way the tools read them: lenient tail, every link layer ------

_PACKET_TYPES: Final = sorted(PACKET_LINKTYPES)


def _link_frames(payload: bytes) -> list[tuple[int, bytes]]:
    """``payload`` as a UDP datagram framed by each link layer the tools read."""
    v4 = build_udp(UdpPacket("127.0.0.1", 40000, "127.0.0.1", 47700, payload))
    # IPv6 + a destination-options header (skipped) + UDP (checksum unchecked on read).
    udp = (40000).to_bytes(2, "big") + (47700).to_bytes(2, "big")
    udp += (8 + len(payload)).to_bytes(2, "big") + b"\0\0" + payload
    ext = bytes([17, 0]) + b"\x01\x04\0\0\0\0"
    v6 = b"\x60\0\0\0" + (len(ext) + len(udp)).to_bytes(2, "big") + bytes([60, 64])
    v6 += b"\0" * 15 + b"\1" + b"\0" * 15 + b"\1" + ext + udp
    eth = b"\0" * 12
    return [
        (LINKTYPE_RAW, v4),
        (LINKTYPE_RAW, v6),
        (LINKTYPE_ETHERNET, eth + b"\x08\x00" + v4),
        (LINKTYPE_ETHERNET, eth + b"\x81\x00\x00\x05\x86\xdd" + v6),  # VLAN 5
        (LINKTYPE_LINUX_SLL, b"\0\0\x03\x04\0\x06" + b"\0" * 8 + b"\x08\x00" + v4),
        (LINKTYPE_LINUX_SLL2, b"\x86\xdd\0\0" + b"\0" * 16 + v6),
        (LINKTYPE_NULL, (2).to_bytes(4, "little") + v4),
    ]


def _udp_demux(data: bytes) -> None:
    # The first byte picks the link type, so one corpus reaches every link layer.
    if not data:
        raise CaptureError("empty")
    pkt = udp_from_link(_PACKET_TYPES[data[0] % len(_PACKET_TYPES)], data[1:])
    if len(pkt.payload) > len(data):
        raise AssertionError("a datagram longer than its packet")


def _udp_demux_seeds() -> list[bytes]:
    return [bytes([_PACKET_TYPES.index(lt)]) + f for lt, f in _link_frames(_frame())]


def _capture_as_tools_read(data: bytes) -> None:
    """Strict and lenient reads must agree: same records; the lenient one stops
    at a truncated tail with a warning instead of an error, and at nothing else."""
    strict: list[CaptureRecord] = []
    err: CaptureError | None = None
    try:
        for r in open_capture(io.BytesIO(data)):
            strict.append(r)  # noqa: PERF402 - keep the records read before an error
    except CaptureError as exc:
        err = exc
    warnings: list[str] = []
    lenient: list[CaptureRecord] = []
    try:
        for r in open_capture(io.BytesIO(data), warn=warnings.append):
            lenient.append(r)  # noqa: PERF402 - likewise
    except CaptureError as exc:
        if err is None or exc.reason != err.reason:
            raise AssertionError(f"lenient read failed ({exc}) where strict gave {err}") from exc
        raise
    if lenient != strict:
        raise AssertionError("the lenient read returned other records than the strict one")
    if bool(warnings) != (err is not None):
        raise AssertionError(f"warned {warnings} for strict error {err}")
    demux = UdpDemux()
    for r in lenient:
        demux.feed(r)
    if demux.stats.packets != len(lenient):
        raise AssertionError("the demultiplexer lost count")
    if err is not None:
        raise err  # the (allowed) truncation, now that both reads agreed on it


def _tool_capture_seeds() -> list[bytes]:
    frames = _link_frames(_frame())
    a = io.BytesIO()
    with PcapngWriter(a) as w:
        for k, (lt, f) in enumerate(frames):
            w.write(CaptureRecord(1_000_000 * (k + 1), lt, f))
    b = io.BytesIO()
    with PcapWriter(b, LINKTYPE_ETHERNET) as pw:
        for k, (lt, f) in enumerate(frames):
            if lt == LINKTYPE_ETHERNET:
                pw.write(CaptureRecord(1_000 * (k + 1), lt, f))
    return [a.getvalue(), b.getvalue()]


def _toml(data: bytes) -> None:
    from hrc.settings import parse_toml  # noqa: PLC0415

    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise ConfigError("not UTF-8") from None
    parse_toml(text, source="fuzz.toml")


def _toml_seeds() -> list[bytes]:
    daemon = Path(__file__).resolve().parents[2] / "daemons" / "human-sim.toml"
    files = [daemon.read_bytes()] if daemon.is_file() else []
    # Valid, and deep: one mutation repeating "[" takes them past the ~500 levels
    # tomllib's recursion survives (~340 for inline tables) -- the crash the config
    # targets never reached. Mostly deep seeds, so the mutations mostly start there.
    deep = [
        b"a = " + b"[" * 400 + b"1" + b"]" * 400 + b"\n",
        b"b = [" + b"[ " * 399 + b"2.5" + b" ]" * 399 + b"]\n",
        b"[t]\nc = " + b"[" * 200 + b"{x=" * 60 + b"1" + b"}" * 60 + b"]" * 200 + b"\n",
        b"t = " + b"{x=" * 150 + b"1" + b"}" * 150 + b"\n",
        b'[s]\nk = [{a = [1, 2.5, "x"]}, {b = {c = true}}]\n[[arr]]\nd = 1979-05-27\n',
    ]
    return files + deep


class _FileTarget:
    """Text formats read from files: the input goes to one file in a scratch folder."""

    def __init__(self, name: str, load: Callable[[Path], object]) -> None:
        self._dir = Path(tempfile.mkdtemp(prefix=f"hrc-fuzz-{name}-"))
        self.name, self.load = name, load

    def path(self, file: str) -> Path:
        return self._dir / file

    def run_file(self, file: str) -> Callable[[bytes], None]:
        def run(data: bytes) -> None:
            self.path(file).write_bytes(data)
            self.load(self._dir / file)

        return run


def _grammar(data: bytes) -> None:
    from hrc.gep.grammar import parse_grammar  # noqa: PLC0415

    parse_grammar(data.decode("utf-8", errors="replace"))


def _demo_target() -> Target:
    from hrc.demos.format import (  # noqa: PLC0415
        CLOCK,
        HUMAN_COLUMNS,
        HUMAN_FILE,
        DemoMeta,
        Demonstration,
        read_demo,
        write_demo,
    )

    ft = _FileTarget("demo", lambda p: read_demo(p.parent))
    meta = DemoMeta(
        gesture="wave",
        human_rate_hz=87.0,
        robot_rate_hz=250.0,
        clock=CLOCK,
        calibration={},
        created="2026-01-01T00:00:00",
    )
    n = 4
    human = np.zeros((n, len(HUMAN_COLUMNS)))
    human[:, 0] = 1  # session id (0 is reserved)
    human[:, 1] = np.arange(1, n + 1)  # seq
    h_t = np.arange(n, dtype=np.float64) * 0.0115
    r_t = np.arange(8, dtype=np.float64) * 0.004
    demo = Demonstration(meta, h_t, human, r_t, np.zeros((8, 7)), None)
    write_demo(ft.path(""), demo)
    seed = ft.path(HUMAN_FILE).read_bytes()
    return Target("demo-csv", ft.run_file(HUMAN_FILE), [seed], (ConfigError,), 8192)


def _config_target(which: str) -> Target:
    from hrc.human.config import load_human_config  # noqa: PLC0415
    from hrc.robot.config import load_robot_config  # noqa: PLC0415

    root = Path(__file__).resolve().parents[2] / "daemons"
    load: Callable[[Path], object]
    if which == "robot":
        load, seed_files = load_robot_config, ["robot.toml", "robot-sim.toml"]
    else:
        load, seed_files = load_human_config, ["human.toml", "human-sim.toml"]
    ft = _FileTarget(f"{which}-config", load)
    seeds = [(root / f).read_bytes() for f in seed_files if (root / f).is_file()]
    # Relative model paths resolve next to the file: the bundled models need no copy.
    seeds = [s.replace(b'"intent.onnx"', b'"bundled:intent.onnx"') for s in seeds]
    return Target(f"{which}-config", ft.run_file("c.toml"), seeds or [b""], (ConfigError,), 16384)


def targets() -> dict[str, Target]:
    """Every fuzz target, by name."""
    from hrc.gep.grammar import builtin_grammar  # noqa: PLC0415

    pcap_seed, pcapng_seed = _capture_seeds()
    ts = [
        Target("datagram", _datagram, [_frame(), *_controls()], (DecodeError,), 1500),
        Target(
            "control-body",
            _control_body,
            [c[16:-8] for c in _controls()]
            + [msgpack.packb({"type": "status", "uptime_s": 1.0, "counters": {"a": 1, "x": 2.0}})],
            (DecodeError,),
            1100,
        ),
        Target(
            "glove-framer",
            _framer,
            [encode_burst((k, 2 * k, 255, 3, 4)) * 2 for k in range(8)],
            (),
            2048,
        ),
        Target("pcap", _capture(PcapReader), [pcap_seed], (DecodeError,)),
        Target("pcapng", _capture(PcapngReader), [pcapng_seed], (DecodeError,)),
        Target(
            "capture-tools",
            _capture_as_tools_read,
            [pcap_seed, pcapng_seed, *_tool_capture_seeds()],
            (DecodeError,),
            8192,
        ),
        Target("udp-demux", _udp_demux, _udp_demux_seeds(), (DecodeError,), 1600),
        Target("toml", _toml, _toml_seeds(), (ConfigError,), 16384),
        Target(
            "grammar",
            _grammar,
            [builtin_grammar("gestures").encode()],
            (ConfigError,),
            4096,
        ),
        Target("datagram-mac", _mac_datagram, _mac_seeds(), (DecodeError,), 1500),
        Target(
            "key-file",
            _key_file,
            [b"# c\nhrc-key-v1 1 " + bytes(range(32)).hex().encode() + b"\n"],
            (ConfigError,),
            512,
        ),
        _demo_target(),
        _config_target("robot"),
        _config_target("human"),
    ]
    return {t.name: t for t in ts}


# -- the run ------------------------------------------------------------------------


def fuzz_target(
    target: Target,
    seconds: float,
    *,
    seed: int = 0,
    max_execs: int | None = None,
    crash_dir: Path | None = None,
) -> TargetReport:
    """Fuzz one target for ``seconds`` (or ``max_execs`` inputs)."""
    rng = random.Random(f"{seed}:{target.name}")
    report = TargetReport(target.name)
    corpus = list(target.seeds)
    t0 = time.monotonic()
    end = t0 + seconds
    while time.monotonic() < end and (max_execs is None or report.execs < max_execs):
        base = rng.choice(corpus) if corpus else b""
        data = (
            base if report.execs < len(target.seeds) else mutate(rng, base, corpus, target.max_len)
        )
        report.execs += 1
        try:
            target.run(data)
        except target.allowed as exc:
            report.rejected[getattr(exc, "reason", "") or type(exc).__name__] += 1
            continue
        except Exception as exc:  # noqa: BLE001 - a crash is what we are looking for
            report.crashes.append(_crash(target, data, exc, crash_dir))
            continue
        report.accepted += 1
        # Valid but different inputs widen the corpus (bounded).
        if len(corpus) < 256 and data not in corpus:
            corpus.append(data)
    report.seconds = time.monotonic() - t0
    return report


def _crash(
    target: Target, data: bytes, exc: BaseException, crash_dir: Path | None
) -> dict[str, str]:
    out = {
        "error": f"{type(exc).__name__}: {exc}"[:500],
        "where": "".join(traceback.format_tb(exc.__traceback__)[-2:])[-800:],
        "input_hex": data.hex()[:4096],
    }
    if crash_dir is not None:
        crash_dir.mkdir(parents=True, exist_ok=True)
        name = f"{target.name}-{abs(hash(data)) & 0xFFFFFFFF:08x}.bin"
        (crash_dir / name).write_bytes(data)
        out["file"] = str(crash_dir / name)
    return out


def run(
    minutes: float = 1.0,
    *,
    names: Sequence[str] | None = None,
    seed: int = 0,
    crash_dir: Path | None = None,
) -> dict[str, TargetReport]:
    """Share ``minutes`` among the targets; return a report per target."""
    all_targets = targets()
    chosen = list(names) if names else list(all_targets)
    unknown = [n for n in chosen if n not in all_targets]
    if unknown:
        raise ConfigError(f"unknown fuzz target(s) {unknown}; known: {sorted(all_targets)}")
    per = minutes * 60.0 / len(chosen)
    return {n: fuzz_target(all_targets[n], per, seed=seed, crash_dir=crash_dir) for n in chosen}


def format_table(reports: dict[str, TargetReport]) -> str:
    lines = [
        f"{'target':14} {'execs':>9} {'per s':>8} {'accepted':>9} {'crashes':>8}  top rejections"
    ]
    for name, r in reports.items():
        d = r.as_dict()
        top = ", ".join(f"{k} {v}" for k, v in list(d["rejected"].items())[:4])
        row = f"{name:14} {r.execs:>9} {d['execs_per_s']:>8} {r.accepted:>9} {len(r.crashes):>8}"
        lines.append(f"{row}  {top}")
    return "\n".join(lines)


def to_json(reports: dict[str, TargetReport]) -> str:
    return json.dumps({n: r.as_dict() for n, r in reports.items()}, indent=2)
