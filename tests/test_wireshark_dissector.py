"""The Lua dissector (protocol/wireshark/hrc.lua) against the golden vectors, via tshark."""

from __future__ import annotations

import json
import math
import os
import random
import shutil
import struct
import subprocess
from pathlib import Path
from typing import Any

import msgpack
import pytest

from hrc.fingers import FINGERS
from hrc.wire.vectors import reseal

REPO = Path(__file__).resolve().parents[1]
VECTOR_DIR = REPO / "protocol" / "vectors"
DISSECTOR = REPO / "protocol" / "wireshark" / "hrc.lua"
PORT = 47700
AXES = ("x", "y", "z")
LINKTYPE_RAW = 101
#: PI_ERROR, as tshark's JSON prints ``_ws.expert.severity``.
SEVERITY_ERROR = str(0x00800000)

pytestmark = pytest.mark.needs_tool("tshark")


def tshark_path() -> str:
    path = shutil.which("tshark")
    if path is None:
        msg = "tshark (Wireshark's CLI) is not installed; the dissector cannot be exercised"
        if os.environ.get("CI", "").lower() == "true":  # same policy as conftest.IN_CI
            pytest.fail(msg + " (CI=true: this check is mandatory)")
        pytest.skip(msg)
    return path


# ------------------------------------------------------ tiny IPv4/UDP + pcap writer


def inet_checksum(data: bytes) -> int:
    if len(data) % 2:
        data += b"\x00"
    total = sum(struct.unpack(f"!{len(data) // 2}H", data))
    while total >> 16:
        total = (total & 0xFFFF) + (total >> 16)
    return ~total & 0xFFFF


def ipv4_udp(
    payload: bytes,
    *,
    sport: int = 50000,
    dport: int = PORT,
    src: bytes = bytes([192, 168, 7, 10]),
    dst: bytes = bytes([192, 168, 7, 20]),
    ident: int = 1,
) -> bytes:
    """One IPv4 packet carrying one UDP datagram, both checksums correct."""
    udp_len = 8 + len(payload)
    pseudo = src + dst + struct.pack("!BBH", 0, 17, udp_len)
    udp_sum = inet_checksum(pseudo + struct.pack("!HHHH", sport, dport, udp_len, 0) + payload)
    udp = struct.pack("!HHHH", sport, dport, udp_len, udp_sum or 0xFFFF)
    ip = bytearray(
        struct.pack(
            "!BBHHHBBH4s4s", 0x45, 0, 20 + udp_len, ident & 0xFFFF, 0x4000, 64, 17, 0, src, dst
        )
    )
    ip[10:12] = struct.pack("!H", inet_checksum(bytes(ip)))
    return bytes(ip) + udp + payload


def write_pcap(path: Path, packets: list[bytes], linktype: int = LINKTYPE_RAW) -> None:
    """Classic pcap, little-endian, microsecond timestamps (1 ms apart)."""
    with path.open("wb") as f:
        f.write(struct.pack("<IHHiIII", 0xA1B2C3D4, 2, 4, 0, 0, 262144, linktype))
        for i, pkt in enumerate(packets):
            t_us = 1_700_000_000_000_000 + 1000 * i
            f.write(struct.pack("<IIII", t_us // 1_000_000, t_us % 1_000_000, len(pkt), len(pkt)))
            f.write(pkt)


def test_helper_checksums() -> None:
    # RFC 1071 example words sum to 0xddf2 -> checksum 0x220d.
    assert inet_checksum(bytes.fromhex("0001f203f4f5f6f7")) == 0x220D
    pkt = ipv4_udp(b"hello")
    assert inet_checksum(pkt[:20]) == 0
    pseudo = pkt[12:20] + struct.pack("!BBH", 0, 17, len(pkt) - 20)
    assert inet_checksum(pseudo + pkt[20:]) == 0


# ------------------------------------------------------------------ running tshark


def pairs_hook(pairs: list[tuple[str, Any]]) -> list[tuple[str, Any]]:
    return pairs  # keep duplicate keys (tshark repeats them within one object)


def flatten(obj: Any, out: dict[str, list[Any]]) -> dict[str, list[Any]]:
    """Every field name -> its values in tree order; ``NAME_raw`` -> raw hex."""
    if isinstance(obj, list) and all(isinstance(p, tuple) for p in obj):
        for key, value in obj:
            if key.endswith("_raw"):
                out.setdefault(key, []).append(value[0] if isinstance(value, list) else value)
            elif isinstance(value, list) and value and isinstance(value[0], tuple):
                out.setdefault(key, []).append("")
                flatten(value, out)
            else:
                out.setdefault(key, []).append(value)
    return out


def run_tshark(pcap: Path, *extra: str) -> list[dict[str, list[Any]]]:
    cmd = [
        tshark_path(),
        "-n",
        "-X",
        f"lua_script:{DISSECTOR}",
        "-o",
        f"hrc.udp_port:{PORT}",
        "-o",
        "hrc.verify_crc:TRUE",
        "-o",
        "ip.check_checksum:TRUE",
        "-o",
        "udp.check_checksum:TRUE",
        "-r",
        str(pcap),
        "-T",
        "json",
        "-x",
        *extra,
    ]
    proc = subprocess.run(cmd, capture_output=True, check=False, timeout=120)
    stderr = proc.stderr.decode("utf-8", "replace")
    assert proc.returncode == 0, stderr
    assert "lua" not in stderr.lower(), stderr
    packets = json.loads(proc.stdout.decode("utf-8"), object_pairs_hook=pairs_hook)
    result = []
    for pkt in packets:
        source = dict(pkt)["_source"]
        layers = dict(source)["layers"]
        fields = flatten(layers, {})
        assert "_ws.lua.error" not in fields, fields.get("_ws.expert.message")
        result.append(fields)
    return result


def load_vectors() -> list[tuple[str, bytes, dict[str, Any]]]:
    out = []
    for p in sorted(VECTOR_DIR.glob("*.bin")):
        expected = json.loads(p.with_suffix(".json").read_text(encoding="utf-8"))
        out.append((p.stem, p.read_bytes(), expected))
    return out


VECTORS = load_vectors()
VALID = [v for v in VECTORS if v[2]["valid"]]
INVALID = [v for v in VECTORS if not v[2]["valid"]]


@pytest.fixture(scope="module")
def valid_packets(tmp_path_factory: pytest.TempPathFactory) -> list[dict[str, list[Any]]]:
    pcap = tmp_path_factory.mktemp("dissector") / "valid.pcap"
    write_pcap(pcap, [ipv4_udp(d, ident=i) for i, (_, d, _) in enumerate(VALID)])
    packets = run_tshark(pcap)
    assert len(packets) == len(VALID)
    return packets


@pytest.fixture(scope="module")
def invalid_packets(tmp_path_factory: pytest.TempPathFactory) -> list[dict[str, list[Any]]]:
    pcap = tmp_path_factory.mktemp("dissector") / "invalid.pcap"
    write_pcap(pcap, [ipv4_udp(d, ident=i) for i, (_, d, _) in enumerate(INVALID)])
    packets = run_tshark(pcap)
    assert len(packets) == len(INVALID)
    return packets


def one(fields: dict[str, list[Any]], name: str) -> Any:
    values = fields.get(name)
    assert values is not None, f"{name} missing"
    assert len(values) == 1, f"{name}: {values}"
    return values[0]


def as_int(text: str) -> int:
    return int(text, 0)


def error_experts(fields: dict[str, list[Any]]) -> set[str]:
    """hrc expert-info names present in the packet."""
    return {
        k
        for k in fields
        if k.startswith("hrc.")
        and k[4:].startswith(
            ("bad_", "oversized", "too_deep", "missing_field", "mac_unverified", "unknown_key")
        )
    }


# ------------------------------------------------------------------------- tests


def test_every_packet_is_hrc_with_good_checksums(
    valid_packets: list[dict[str, list[Any]]],
) -> None:
    for (name, data, exp), f in zip(VALID, valid_packets, strict=True):
        assert "hrc" in f, name
        assert one(f, "udp.dstport") == str(PORT)
        assert one(f, "ip.checksum.status") == "2" or one(f, "ip.checksum.status") == "1"
        assert one(f, "udp.checksum.status") == "1", name  # our helper's checksum is right
        assert one(f, "hrc.magic") == "HR"
        assert one(f, "hrc_raw") == data.hex(), name
        assert one(f, "hrc.trailer_raw") == data[-8:].hex()
        if exp["trailer_kind"] == 1:  # MAC vectors: key id shown, the tag cannot be checked
            assert as_int(one(f, "hrc.trailer.key_id")) == exp["mac_key_id"], name
            assert one(f, "hrc.trailer.mac.tag").replace(":", "") == data[-7:].hex(), name
            assert error_experts(f) == {"hrc.mac_unverified"}, (name, error_experts(f))
        else:
            assert one(f, "hrc.trailer.crc.status") == "1", name
            crc = struct.unpack_from("<I", data, len(data) - 8)[0]
            assert as_int(one(f, "hrc.trailer.crc")) == crc
            assert not (error_experts(f) - {"hrc.unknown_key"}), (name, error_experts(f))
        assert SEVERITY_ERROR not in f.get("_ws.expert.severity", []), name


def test_frame_fields_match_vectors(valid_packets: list[dict[str, list[Any]]]) -> None:
    checked = 0
    for (name, _, exp), f in zip(VALID, valid_packets, strict=True):
        if exp["kind"] != "frame":
            continue
        checked += 1
        assert one(f, "hrc.version") == str(exp["version"])
        assert one(f, "hrc.kind") == "1"
        assert one(f, "hrc.trailer_kind") == str(exp["trailer_kind"])
        assert as_int(one(f, "hrc.frame.flags")) == exp["flags"], name
        for flag in ("MOCAP_NONE", "MOCAP_STALE", "GLOVE_RESYNC"):
            got = one(f, f"hrc.frame.flags.{flag.lower()}")
            assert got == ("1" if flag in exp["flag_names"] else "0"), (name, flag)
        assert as_int(one(f, "hrc.frame.flags.reserved")) == 0
        assert as_int(one(f, "hrc.frame.markers")) == exp["marker_word"], name
        codes = {"seen": 0, "extrapolated": 1, "lost": 2}
        for finger in FINGERS:
            got = one(f, f"hrc.frame.marker.{finger}")
            assert int(got) == codes[exp["marker_states"][finger]], (name, finger)
            assert int(one(f, f"hrc.frame.pressure.{finger}")) == exp["pressures"][finger]
        assert as_int(one(f, "hrc.frame.session")) == exp["session_id"], name
        assert int(one(f, "hrc.frame.seq")) == exp["seq"], name
        for key in (
            "t_send_ns",
            "t_glove_ns",
            "t_mocap_ns",
            "mocap_frame",
            "glove_counter",
            "glove_missed",
        ):
            assert int(one(f, f"hrc.frame.{key}")) == exp[key], (name, key)
        for finger in FINGERS:
            for axis in AXES:
                want = exp["positions"][finger][axis]
                field = f"hrc.frame.pos.{finger}.{axis}"
                shown = float(one(f, field))
                # tshark prints FT_FLOAT with 6 significant digits...
                assert math.isclose(shown, want, rel_tol=1e-5, abs_tol=0.0), (name, field, shown)
                assert math.copysign(1, shown) == math.copysign(1, want), (name, field)
                # ...and the field's raw bytes pin the exact float32.
                raw = bytes.fromhex(one(f, field + "_raw"))
                assert struct.unpack("<f", raw)[0] == want, (name, field)
                assert struct.pack("<f", want) == raw, (name, field)
    assert checked >= 15


def _scalar_text(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "nil"
    if isinstance(value, bytes):
        return "0x" + value.hex()
    return str(value)


def test_control_fields_match_vectors(valid_packets: list[dict[str, list[Any]]]) -> None:
    checked = 0
    for (name, _, exp), f in zip(VALID, valid_packets, strict=True):
        if exp["kind"] != "control":
            continue
        checked += 1
        assert one(f, "hrc.kind") == "2"
        assert one(f, "hrc.version") == str(exp["version"])
        assert as_int(one(f, "hrc.control.flags")) == 0
        assert int(one(f, "hrc.control.body_len")) == exp["body_len"]
        assert as_int(one(f, "hrc.control.session")) == exp["session_id"]
        assert int(one(f, "hrc.control.seq")) == exp["seq"]
        assert one(f, "hrc.control.type") == exp["type"], name
        assert one(f, "hrc.control.body_raw") == exp["body"]
        body = msgpack.unpackb(bytes.fromhex(exp["body"]), raw=False)
        assert f["hrc.control.key"] == list(body), name
        # Top-level scalar values as text.
        values = f["hrc.control.value"]
        for (key, value), shown in zip(body.items(), values, strict=True):
            if isinstance(value, float):
                assert float(shown) == value, (name, key)
            elif isinstance(value, str | int | bool | bytes) or value is None:
                assert shown == _scalar_text(value), (name, key, shown)
        # Typed fields for the message's own fields present in the body.
        for key, want in exp["fields"].items():
            if key not in body:
                continue
            if key == "markers":
                assert f.get("hrc.control.marker", []) == want, name
            elif key == "counters":
                got = f.get("hrc.control.counter", [])
                assert [g.split(" = ", 1)[0] for g in got] == list(want), name
                for g, (k, v) in zip(got, want.items(), strict=True):
                    shown = g.split(" = ", 1)[1]
                    if isinstance(v, float):
                        assert float(shown) == v, (name, k)
                    else:
                        assert shown == _scalar_text(v), (name, k, shown)
            elif isinstance(want, list):  # explanation lists: one typed field per item
                got = f.get(f"hrc.control.{key}", [])
                if want and isinstance(want[0], float):
                    assert [float(g) for g in got] == want, (name, key, got)
                else:
                    assert got == want, (name, key, got)
            elif isinstance(want, dict):  # explanation next: "class = probability"
                got = f.get(f"hrc.control.{key}", [])
                assert [g.split(" = ", 1)[0] for g in got] == list(want), (name, key)
                assert [float(g.split(" = ", 1)[1]) for g in got] == list(want.values())
            elif isinstance(want, float):
                assert math.isclose(float(one(f, f"hrc.control.{key}")), want, rel_tol=1e-14), (
                    name,
                    key,
                )
            elif isinstance(want, int):
                assert int(one(f, f"hrc.control.{key}")) == want, (name, key)
            else:
                assert one(f, f"hrc.control.{key}") == want, (name, key)
    assert checked >= 25


# Which expert info the dissector raises for each DecodeError reason.
EXPERT_FOR_REASON = {
    "short": {"hrc.bad_length"},
    "long": {"hrc.bad_length"},
    "bad_magic": {"hrc.bad_magic"},
    "bad_version": {"hrc.bad_version"},
    "bad_kind": {"hrc.bad_kind"},
    "bad_trailer_kind": {"hrc.bad_trailer_kind", "hrc.mac_unverified"},
    "bad_trailer": {"hrc.bad_crc", "hrc.bad_pad"},
    "bad_flags": {"hrc.bad_flags"},
    "bad_reserved": {"hrc.bad_reserved"},
    "bad_position": {"hrc.bad_position"},
    "bad_session": {"hrc.bad_session"},
    "bad_markers": {"hrc.bad_markers"},
    "oversized": {"hrc.oversized"},
    "bad_msgpack": {"hrc.bad_msgpack"},
    "too_deep": {"hrc.too_deep"},
    "bad_message_type": {"hrc.bad_message_type"},
    "missing_field": {"hrc.missing_field"},
    "bad_field": {"hrc.bad_field"},
}


def test_bad_crc_is_flagged(invalid_packets: list[dict[str, list[Any]]]) -> None:
    by_name = {n: f for (n, _, _), f in zip(INVALID, invalid_packets, strict=True)}
    for name in ("frame_bad_crc", "control_bad_crc", "frame_corrupt_body", "control_corrupt_body"):
        f = by_name[name]
        assert one(f, "hrc.trailer.crc.status") == "0", name
        assert "hrc.bad_crc" in f, name
        assert SEVERITY_ERROR in f["_ws.expert.severity"], name
    f = by_name["frame_bad_trailer_padding"]
    assert one(f, "hrc.trailer.crc.status") == "0"
    assert "hrc.bad_pad" in f


def test_invalid_vectors_raise_the_matching_expert(
    invalid_packets: list[dict[str, list[Any]]],
) -> None:
    for (name, data, exp), f in zip(INVALID, invalid_packets, strict=True):
        if len(data) < 4:
            assert "hrc" not in f, name  # nothing to dissect
            continue
        assert "hrc" in f, name
        if "mac_key" in exp:  # a wrong MAC tag: invisible without the key, said so
            assert "hrc.mac_unverified" in error_experts(f), name
            continue
        assert error_experts(f) & EXPERT_FOR_REASON[exp["reason"]], (name, error_experts(f))


def test_heuristic_on_other_ports(tmp_path: Path) -> None:
    picks = [v for v in VALID if v[0] in ("frame_typical", "control_hello", "control_ping")]
    pcap = tmp_path / "other_port.pcap"
    noise = ipv4_udp(b"HR but not hrc at all", sport=40001, dport=40002)
    write_pcap(pcap, [ipv4_udp(d, sport=40001, dport=40002) for _, d, _ in picks] + [noise])
    packets = run_tshark(pcap)
    for (name, data, exp), f in zip(picks, packets, strict=False):
        assert "hrc" in f, name
        assert one(f, "hrc_raw") == data.hex()
        assert one(f, "hrc.trailer.crc.status") == "1"
        if exp["kind"] == "control":
            assert one(f, "hrc.control.type") == exp["type"]
        else:
            assert int(one(f, "hrc.frame.seq")) == exp["seq"]
    assert "hrc" not in packets[-1]


def test_port_preference_moves_the_dissector(tmp_path: Path) -> None:
    """Off the configured port a non-heuristic-looking datagram is not claimed."""
    frame = next(d for n, d, _ in VALID if n == "frame_typical")
    bad = bytearray(frame)
    bad[0:2] = b"XX"  # the heuristic needs the magic; the port table does not
    pcap = tmp_path / "pref.pcap"
    write_pcap(pcap, [ipv4_udp(bytes(bad), dport=47701)])
    assert "hrc" not in run_tshark(pcap)[0]
    moved = run_tshark(pcap, "-o", "hrc.udp_port:47701")
    assert "hrc" in moved[0]
    assert "hrc.bad_magic" in moved[0]


def test_mutated_datagrams_never_break_the_dissector(tmp_path: Path) -> None:
    """Random damage (CRC resealed or not) gives expert info, never a Lua error."""
    rng = random.Random(20240607)
    bases = [d for _, d, _ in VECTORS if len(d) >= 4]
    packets = []
    for i in range(600):
        data = bytearray(rng.choice(bases))
        for _ in range(rng.randint(1, 6)):
            op, j = rng.random(), rng.randrange(len(data) + 1)
            if op < 0.5 and j < len(data):
                data[j] = rng.randrange(256)
            elif op < 0.7:
                data.insert(j, rng.randrange(256))
            elif op < 0.8 and j < len(data):
                del data[j]
            elif op < 0.85:
                del data[j:]
        if rng.random() < 0.6 and len(data) > 8:
            if data[3:4] == b"\x02" and len(data) >= 24:
                data[6:8] = struct.pack("<H", len(data) - 24)
            data = bytearray(reseal(bytes(data[:-8])))
        packets.append(ipv4_udp(bytes(data), ident=i))
    pcap = tmp_path / "fuzz.pcap"
    write_pcap(pcap, packets)
    decoded = run_tshark(pcap)  # asserts no _ws.lua.error in any packet
    assert len(decoded) == len(packets)
    assert sum("hrc" in f for f in decoded) > 500
