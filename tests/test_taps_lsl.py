"""LSL outlets resolved by a pylsl inlet on this machine (LSL kept on the local
host by an lsl_api.cfg: machine scope, no IPv6, a session id of this run only):
stream metadata, and the data of a replayed FRAME capture sample by sample;
timestamps corrected for the read's age and the configured latency; the robot's
intent, decision and joint-command streams."""

from __future__ import annotations

import json
import math
import os
import time
import uuid
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hrc.capture import LINKTYPE_RAW, CaptureRecord, PcapngWriter
from hrc.capture.ipv4 import UdpPacket, build_udp
from hrc.demos.synth import synth_demo
from hrc.fingers import FINGERS
from hrc.robot.frame_replay import capture_frames
from hrc.taps import CommandEvent, DecisionEvent, TapContext, open_taps
from hrc.taps.config import TapsConfig
from hrc.wire import FrameDatagram, MarkerState, decode_frame, encode_frame

SESSION = f"hrc-test-{uuid.uuid4().hex[:12]}"


@pytest.fixture(scope="module")
def pylsl(tmp_path_factory: pytest.TempPathFactory) -> Any:
    cfg = tmp_path_factory.mktemp("lsl") / "lsl_api.cfg"
    cfg.write_text(
        "[ports]\nIPv6 = disable\n"
        "[multicast]\nResolveScope = machine\nListenAddress = 127.0.0.1\n"
        f"[lab]\nSessionID = {SESSION}\nKnownPeers = {{127.0.0.1}}\n"
        "[log]\nlevel = -2\n",
        encoding="utf-8",
    )
    # liblsl reads its configuration once, at its first use in the process.
    os.environ["LSLAPICFG"] = str(cfg)
    import pylsl as lib  # noqa: PLC0415 (the dev extra installs it; the lsl extra for users)

    return lib


def inlet_for(pylsl: Any, source_id: str) -> tuple[Any, Any]:
    found = pylsl.resolve_byprop("source_id", source_id, 1, 30.0)
    assert found, f"no LSL stream {source_id} on this host"
    inlet = pylsl.StreamInlet(found[0], max_buflen=60, recover=False)
    info = inlet.info(30.0)
    # open_stream returns once subscribed: every sample pushed from here on is queued
    # for this inlet, so no settling sleep is needed.
    inlet.open_stream(30.0)
    return inlet, info


def channels(info: Any) -> list[dict[str, str]]:
    out = []
    ch = info.desc().child("channels").child("channel")
    while not ch.empty():
        out.append({k: ch.child_value(k) for k in ("label", "unit", "type", "marker")})
        ch = ch.next_sibling()
    return out


def pull(inlet: Any, n: int, timeout_s: float = 30.0) -> tuple[list[Any], list[float]]:
    data: list[Any] = []
    stamps: list[float] = []
    end = time.monotonic() + timeout_s
    while len(data) < n and time.monotonic() < end:
        d, t = inlet.pull_chunk(timeout=0.2)
        data += d
        stamps += t
    return data, stamps


def replayed_frames(tmp_path: Path) -> list[FrameDatagram]:
    """A FRAME capture (as a session capture holds them), read back as the replay reads it."""
    sd = synth_demo("grab", 0, 5)
    path = tmp_path / "grab.pcapng"
    with PcapngWriter(path, (LINKTYPE_RAW,)) as w:
        for a in sd.accepted[:300]:
            pkt = build_udp(
                UdpPacket("127.0.0.1", 47700, "127.0.0.1", 40000, encode_frame(a.frame))
            )
            w.write(CaptureRecord(1_700_000_000_000_000_000 + a.recv_ns, LINKTYPE_RAW, pkt))
    return [decode_frame(data) for _, data in capture_frames(path)]


def test_human_outlets_carry_the_capture(pylsl: Any, tmp_path: Path) -> None:
    frames = replayed_frames(tmp_path)
    taps = open_taps(
        TapsConfig(lsl=True, lsl_source_id="hrc-test-human"),
        TapContext(role="human", name="bench", mocap_rate_hz=100.0),
    )
    try:
        glove, ginfo = inlet_for(pylsl, "hrc-test-human-glove")
        tips, tinfo = inlet_for(pylsl, "hrc-test-human-fingertips")
        # Metadata: types, rates, labels, units.
        assert ginfo.type() == "Pressure" and ginfo.channel_count() == 5
        assert ginfo.nominal_srate() == pytest.approx(87.0)
        assert ginfo.channel_format() == pylsl.cf_int16
        assert ginfo.name() == "hrc bench glove"
        assert [c["label"] for c in channels(ginfo)] == list(FINGERS)
        assert {c["unit"] for c in channels(ginfo)} == {"raw"}
        assert tinfo.type() == "MoCap" and tinfo.channel_count() == 15
        assert tinfo.nominal_srate() == pytest.approx(100.0)
        tc = channels(tinfo)
        assert tc[0] == {
            "label": "thumb_X",
            "unit": "millimeters",
            "type": "PositionX",
            "marker": "thumb",
        }
        assert tc[-1]["label"] == "pinky_Z" and tc[-1]["type"] == "PositionZ"
        assert ginfo.desc().child_value("manufacturer") == "hrc"
        for f in frames:
            taps.frame(f.t_send_ns, encode_frame(f))
        want_tips = []
        last = None
        for f in frames:
            if f.mocap_frame != last:
                last = f.mocap_frame
                want_tips.append(
                    [
                        math.nan
                        if f.marker_states[i] == MarkerState.LOST
                        else f.positions[3 * i + k]
                        for i in range(5)
                        for k in range(3)
                    ]
                )
        got_g, _ = pull(glove, len(frames))
        got_t, _ = pull(tips, len(want_tips))
    finally:
        taps.close()
    assert got_g == [list(f.pressures) for f in frames]
    np.testing.assert_allclose(np.array(got_t), np.array(want_tips, dtype=np.float32), rtol=1e-6)


def test_timestamps_are_the_read_time_less_the_latency(pylsl: Any) -> None:
    taps = open_taps(
        TapsConfig(lsl=True, lsl_source_id="hrc-test-clock", lsl_latency_ms=5.0),
        TapContext(role="human"),
    )
    try:
        glove, _ = inlet_for(pylsl, "hrc-test-clock-glove")
        tips, _ = inlet_for(pylsl, "hrc-test-clock-fingertips")
        t_read = time.monotonic_ns() - 50_000_000  # read 50 ms before the push
        t_mocap = t_read - 20_000_000
        f = FrameDatagram(
            session_id=1,
            seq=1,
            t_send_ns=t_read + 1000,
            t_glove_ns=t_read,
            t_mocap_ns=t_mocap,
            mocap_frame=9,
            glove_counter=1,
            pressures=(1, 2, 3, 4, 5),
        )
        taps.frame(f.t_send_ns, encode_frame(f))
        _, tg = pull(glove, 1)
        _, tt = pull(tips, 1)
    finally:
        taps.close()
    # On Linux LSL's clock is CLOCK_MONOTONIC, the daemons' clock.
    assert tg[0] == pytest.approx(t_read / 1e9 - 0.005, abs=2e-3)
    assert tt[0] == pytest.approx(t_mocap / 1e9 - 0.005, abs=2e-3)


def test_robot_outlets_intent_decisions_and_joint_commands(pylsl: Any) -> None:
    classes = ("stand", "wave", "grab")
    taps = open_taps(
        TapsConfig(lsl=True, lsl_source_id="hrc-test-robot"),
        TapContext(role="robot", name="arm1", classes=classes),
    )
    try:
        intent, iinfo = inlet_for(pylsl, "hrc-test-robot-intent")
        marks, minfo = inlet_for(pylsl, "hrc-test-robot-decisions")
        cmds, cinfo = inlet_for(pylsl, "hrc-test-robot-commands")
        assert [c["label"] for c in channels(iinfo)] == list(classes)
        assert minfo.type() == "Markers" and minfo.channel_format() == pylsl.cf_string
        assert minfo.nominal_srate() == pylsl.IRREGULAR_RATE
        assert cinfo.channel_count() == 7 and cinfo.nominal_srate() == pytest.approx(250.0)
        assert [c["unit"] for c in channels(cinfo)] == ["radians"] * 6 + ["normalized"]
        now = time.monotonic_ns()
        probs = [(0.9, 0.05, 0.05), (0.2, 0.7, 0.1)]
        for k, p in enumerate(probs):
            taps.intent(now + k, np.array(p))
        taps.decision(now, DecisionEvent(1.25, "wave", "held 0.3 s", probs[1]))
        rows = np.linspace(0, 1, 40 * 7).reshape(40, 7)
        t0 = now - 1_000_000_000
        ev = CommandEvent("wave", rows, 4_000_000, rows_sent=30, approach_ticks=5, t0_ns=t0)
        taps.command(now, ev)
        got_i, _ = pull(intent, 2)
        got_m, _ = pull(marks, 1)
        got_c, tc = pull(cmds, 30)
    finally:
        taps.close()
    np.testing.assert_allclose(got_i, probs, rtol=1e-6)
    assert json.loads(got_m[0][0]) == {
        "gesture": "wave",
        "t_s": 1.25,
        "reason": "held 0.3 s",
        "probs": list(probs[1]),
    }
    np.testing.assert_allclose(got_c, rows[:30], rtol=1e-6)
    want_t = [(t0 + (5 + k) * 4_000_000) / 1e9 for k in range(30)]
    np.testing.assert_allclose(tc, want_t, atol=1e-4)


def test_a_missing_pylsl_is_a_config_error(monkeypatch: pytest.MonkeyPatch) -> None:
    import sys  # noqa: PLC0415

    from hrc.errors import ConfigError  # noqa: PLC0415

    monkeypatch.setitem(sys.modules, "pylsl", None)  # as if not installed
    with pytest.raises(ConfigError, match=r"hrc\[lsl\]"):
        open_taps(TapsConfig(lsl=True), TapContext(role="human"))
