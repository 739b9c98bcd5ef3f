"""The MAC known-answer vector published in protocol/SPEC.md section 4.2."""

from __future__ import annotations

import re
from pathlib import Path

from hrc.wire import MacTrailer, decode_frame, encode_frame
from hrc.wire.vectors import _frame

SPEC = Path(__file__).resolve().parents[1] / "protocol" / "SPEC.md"
TEST_KEY = MacTrailer({1: bytes(range(32))}, 1)  # test-only, published


def _published_frame() -> bytes:
    text = SPEC.read_text(encoding="utf-8")
    section = text[text.index("**Test key (known answer).**") :]
    block = section[section.index("```") + 3 :]
    block = block[: block.index("```")]
    return bytes.fromhex(re.sub(r"\s", "", block))


def test_spec_known_answer_matches_the_reference() -> None:
    data = _published_frame()
    assert len(data) == 124
    assert data == encode_frame(_frame(), TEST_KEY)
    assert data[116:].hex() == "0185e978f31dbeee"
    assert decode_frame(data, TEST_KEY) == _frame()


def test_dissector_shows_trailer_kind_and_key_id(tmp_path: Path) -> None:
    import os  # noqa: PLC0415
    import shutil  # noqa: PLC0415
    import subprocess  # noqa: PLC0415

    import pytest  # noqa: PLC0415

    from hrc.capture import LINKTYPE_RAW, CaptureRecord, PcapngWriter  # noqa: PLC0415
    from hrc.capture.ipv4 import UdpPacket, build_udp  # noqa: PLC0415

    tshark = shutil.which("tshark")
    if tshark is None:
        if os.environ.get("CI") == "true":
            pytest.fail("tshark is required under CI")
        pytest.skip("tshark not installed")
    data = encode_frame(_frame(), MacTrailer({7: bytes(range(32))}, 7))
    cap = tmp_path / "mac.pcapng"
    with PcapngWriter(cap, (LINKTYPE_RAW,)) as w:
        pkt = build_udp(UdpPacket("127.0.0.1", 47700, "127.0.0.1", 40000, data))
        w.write(CaptureRecord(1_700_000_000_000_000_000, LINKTYPE_RAW, pkt))
    lua = SPEC.parent / "wireshark" / "hrc.lua"
    out = subprocess.run(
        [
            tshark,
            "-X",
            f"lua_script:{lua}",
            "-r",
            str(cap),
            "-T",
            "fields",
            "-e",
            "hrc.trailer_kind",
            "-e",
            "hrc.trailer.key_id",
            "-e",
            "hrc.trailer.mac.tag",
        ],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    ).stdout.split()
    assert out == ["1", "7", data[117:].hex()]
