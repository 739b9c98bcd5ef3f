"""MCAP session logs read back with the ``mcap`` reader: the robot daemon's log of a
replayed wave capture (counts, schemas, timestamps against what the daemon did),
and ``hrc-robot capture-to-mcap`` on a session capture with every record kind,
damaged records included (counted, never fatal; hypothesis over garbage)."""

from __future__ import annotations

import asyncio
import itertools
import json
import time
from collections import Counter
from pathlib import Path
from typing import Any

import pytest
from conftest import async_wait_until, free_port
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from hrc.capture import LINKTYPE_RAW, LINKTYPE_USER0, LINKTYPE_USER1, CaptureRecord, PcapngWriter
from hrc.capture.ipv4 import UdpPacket, build_udp
from hrc.cli.robot import main as robot_main
from hrc.demos.synth import synth_demo
from hrc.glove.message import encode_burst
from hrc.mocap.record import encode_mocap_record
from hrc.mocap.sample import MocapSample
from hrc.models import INTENT, RESPONSES, bundled
from hrc.robot.config import IntentConfig, ResponsesConfig, RobotConfig, RobotNetworkConfig
from hrc.robot.daemon import RobotDaemon
from hrc.robot.frame_replay import replay_frames
from hrc.taps.capture import capture_to_mcap
from hrc.taps.config import TapsConfig
from hrc.taps.records import SCHEMAS
from hrc.wire import ControlDatagram, Explanation, MarkerState, Ping, encode_control, encode_frame
from tests.test_taps_core import conforms

T0 = 1_700_000_000_000_000_000




def read_mcap(path: Path) -> tuple[Any, list[tuple[str, int, dict[str, Any]]]]:
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        msgs = [
            (ch.topic, m.log_time, json.loads(m.data))
            for _, ch, m in reader.iter_messages(log_time_order=False)
        ]
        meta = {r.name: dict(r.metadata) for r in reader.iter_metadata()}
    assert summary is not None
    for sid, schema in summary.schemas.items():
        assert schema.encoding == "jsonschema", sid
        assert json.loads(schema.data)["type"] == "object"
    for ch in summary.channels.values():
        assert ch.message_encoding == "json"
    return (summary, meta), msgs


def check_schemas(summary: Any, msgs: list[tuple[str, int, dict[str, Any]]]) -> None:
    by_topic = {ch.topic: summary.schemas[ch.schema_id] for ch in summary.channels.values()}
    for topic, _, body in msgs:
        schema = json.loads(by_topic[topic].data)
        assert by_topic[topic].name in SCHEMAS
        conforms(body, schema, topic)


# -- the robot daemon ---------------------------------------------------------------------


def wave_capture(path: Path, port: int) -> int:
    sd = synth_demo("wave", 0, 7)  # seed 7: not one the bundled model was trained on
    frames = [(a.recv_ns, encode_frame(a.frame)) for a in sd.accepted]
    with PcapngWriter(path, (LINKTYPE_RAW,)) as w:
        for recv, data in frames:
            pkt = build_udp(UdpPacket("127.0.0.1", port, "127.0.0.1", 40000, data))
            w.write(CaptureRecord(T0 + recv - frames[0][0], LINKTYPE_RAW, pkt))
    return len(frames)


@pytest.mark.slow
def test_robot_daemon_logs_frames_decisions_explanations_commands(tmp_path: Path) -> None:
    port = free_port()
    n_frames = wave_capture(tmp_path / "wave.pcapng", port)
    out = tmp_path / "robot.mcap"
    cfg = RobotConfig(
        intent=IntentConfig(model=str(bundled(INTENT))),
        network=RobotNetworkConfig(human_port=port),
        responses=ResponsesConfig(**{g: str(bundled(f)) for g, f in RESPONSES.items()}),
        taps=TapsConfig(mcap_path=str(out)),
    )

    async def scenario() -> RobotDaemon:
        rd = RobotDaemon(cfg)
        task = asyncio.create_task(rd.run())
        try:
            await asyncio.wait_for(rd.ready.wait(), 60)
            assert rd._transport is not None
            robot = rd._transport.get_extra_info("sockname")[:2]
            await replay_frames(
                tmp_path / "wave.pcapng", robot, bind=("127.0.0.1", port), realtime=False
            )
            await async_wait_until(  # the wave response runs on the servo grid
                lambda: rd.state.decisions and not rd.state.running and rd.servo.results,
                90,
                "the wave response to finish",
            )
            await async_wait_until(  # the newest servo statistics have reached the taps
                lambda: rd.servo.last_stats and rd._tap_stats is rd.servo.last_stats,
                what="the servo statistics tapped",
            )
        finally:
            rd.stop()
            await asyncio.wait_for(task, 30)
        return rd

    t_before = time.time_ns()
    rd = asyncio.run(asyncio.wait_for(scenario(), 120))
    (summary, meta), msgs = read_mcap(out)
    counts = Counter(t for t, _, _ in msgs)
    accepted = rd.receiver.counters["frames"]
    assert 0 < accepted <= n_frames
    assert counts["/hrc/frame"] == accepted
    assert counts["/hrc/intent"] == rd.state.steps == accepted
    assert counts["/hrc/decision"] == len(rd.state.decisions) == 1
    assert counts["/hrc/explanation"] == 3  # decision, action, done
    assert counts["/hrc/command"] == 1
    result = rd.servo.results[0]
    assert counts["/hrc/joint_command"] == result.rows_sent > 0
    assert counts["/hrc/servo_stats"] >= 1
    assert summary.statistics.channel_message_counts  # the summary section is there
    check_schemas(summary, msgs)
    # Timestamps: Unix ns of this run, and the command rows on the servo grid.
    assert all(t_before - 10**9 < t < time.time_ns() for _, t, _ in msgs)
    offset = int(meta["hrc"]["monotonic_offset_ns"])
    rows = [(t, b) for topic, t, b in msgs if topic == "/hrc/joint_command"]
    rows.sort(key=lambda r: r[1]["row"])
    period = int(cfg.servo.period_ms * 1e6)
    assert rows[0][0] - offset == result.t0_ns + result.approach_ticks * period
    assert all(b - a == period for (a, _), (b, _) in itertools.pairwise(rows))
    decision = next(b for topic, _, b in msgs if topic == "/hrc/decision")
    assert decision["gesture"] == "wave" == rd.state.decisions[0].gesture
    assert set(decision["probs"]) == set(rd.model.spec.classes)
    events = [
        b["event"]
        for topic, _, b in sorted(msgs, key=lambda m: m[1])
        if topic == "/hrc/explanation"
    ]
    assert events == ["decision", "action", "done"]
    assert meta["hrc"]["role"] == "robot" and "json" in meta["config"]
    assert json.loads(meta["config"]["json"])["taps"]["mcap_path"] == str(out)
    assert meta["model"]["path"] == cfg.intent.model


# -- capture-to-mcap --------------------------------------------------------------------------


def sample(t_ns: int, frame: int) -> MocapSample:
    pos = tuple(float(i) for i in range(15))
    states = (MarkerState.SEEN,) * 4 + (MarkerState.LOST,)
    return MocapSample(t_ns=t_ns, frame=frame, positions=pos, states=states)


def session_capture(path: Path, extra: list[CaptureRecord] | None = None) -> dict[str, int]:
    """Glove reads, mocap records, FRAMEs, a ping and an explanation CONTROL."""
    sd = synth_demo("grab", 0, 3)
    recs: list[CaptureRecord] = []
    t = T0
    n_glove = 40
    for k in range(n_glove):
        t += 11_500_000
        recs.append(CaptureRecord(t, LINKTYPE_USER0, encode_burst((k % 200, 1, 2, 3, 4))))
        if k % 2 == 0:
            recs.append(CaptureRecord(t + 1000, LINKTYPE_USER1, encode_mocap_record(sample(t, k))))
    frames = [encode_frame(a.frame) for a in sd.accepted[:25]]
    for i, data in enumerate(frames):
        pkt = build_udp(UdpPacket("127.0.0.1", 47700, "127.0.0.1", 40000, data))
        recs.append(CaptureRecord(T0 + i * 11_500_000 + 5000, LINKTYPE_RAW, pkt))
    ping = encode_control(ControlDatagram(5, 1, Ping(id=1, t1_ns=123)))
    ex = Explanation(
        event="decision",
        t_s=2.5,
        n=1,
        decoder="threshold",
        gesture="grab",
        prob=0.9,
        history=(0.5, 0.9),
        pressure=(0.1,) * 5,
        colour=("#19e600",) * 5,
    )
    expl = encode_control(ControlDatagram(6, 1, ex))
    for i, data in enumerate((ping, expl)):
        pkt = build_udp(UdpPacket("127.0.0.1", 40000, "127.0.0.1", 47710, data))
        recs.append(CaptureRecord(T0 + 2_000_000_000 + i, LINKTYPE_RAW, pkt))
    recs.extend(extra or [])
    recs.sort(key=lambda r: r.t_ns)
    with PcapngWriter(path, (LINKTYPE_USER0, LINKTYPE_USER1, LINKTYPE_RAW)) as w:
        for r in recs:
            w.write(r)
    return {"glove_reads": n_glove, "mocap": n_glove // 2, "frames": len(frames), "control": 2}


def test_capture_to_mcap_cli_writes_every_stream(tmp_path: Path, capsys: Any) -> None:
    cap = tmp_path / "session.pcapng"
    want = session_capture(cap)
    out = tmp_path / "session.mcap"
    assert robot_main(["capture-to-mcap", str(cap), "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "/hrc/frame 25" in printed
    (summary, meta), msgs = read_mcap(out)
    counts = Counter(t for t, _, _ in msgs)
    assert counts["/hrc/frame"] == want["frames"]
    assert counts["/hrc/mocap"] == want["mocap"]
    assert counts["/hrc/control"] == want["control"]
    assert counts["/hrc/explanation"] == 1 and counts["/hrc/decision"] == 1
    # The framer needs the next burst to confirm a frame; all but the last are out.
    assert want["glove_reads"] - 2 <= counts["/hrc/glove"] <= want["glove_reads"]
    check_schemas(summary, msgs)
    assert min(t for _, t, _ in msgs) > T0  # the capture's own (Unix) times
    glove = [b for t, _, b in sorted(msgs, key=lambda m: m[1]) if t == "/hrc/glove"]
    assert [g["pressure"]["thumb"] for g in glove[:5]] == [0, 1, 2, 3, 4]
    mocap = next(b for t, _, b in msgs if t == "/hrc/mocap")
    assert mocap["marker"]["pinky"] == "lost" and mocap["fingertip"]["thumb"]["y"] == 1.0
    assert meta["source"]["capture"] == str(cap)
    # Never overwritten without --force; --force does.
    assert robot_main(["capture-to-mcap", str(cap), "-o", str(out)]) == 2
    assert robot_main(["capture-to-mcap", str(cap), "-o", str(out), "--force"]) == 0


def test_capture_to_mcap_rejects_what_is_not_a_capture(tmp_path: Path, capsys: Any) -> None:
    bad = tmp_path / "bad.pcapng"
    bad.write_bytes(b"not a capture at all")
    assert robot_main(["capture-to-mcap", str(bad), "-o", str(tmp_path / "x.mcap")]) == 2
    assert "hrc-robot:" in capsys.readouterr().err


@settings(max_examples=15, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    st.lists(
        st.tuples(
            st.sampled_from([LINKTYPE_USER0, LINKTYPE_USER1, LINKTYPE_RAW]), st.binary(max_size=200)
        ),
        max_size=12,
    )
)
@pytest.mark.slow
def test_capture_to_mcap_counts_garbage_and_keeps_the_rest(
    tmp_path: Path, garbage: list[tuple[int, bytes]]
) -> None:
    extra = [
        CaptureRecord(T0 + 3_000_000_000 + i, lt, data) for i, (lt, data) in enumerate(garbage)
    ]
    cap = tmp_path / "g.pcapng"
    want = session_capture(cap, extra)
    counts = capture_to_mcap(cap, tmp_path / "g.mcap")
    _, msgs = read_mcap(tmp_path / "g.mcap")
    got = Counter(t for t, _, _ in msgs)
    assert got["/hrc/frame"] >= want["frames"]  # random bytes are never a valid FRAME...
    assert got["/hrc/frame"] == counts["/hrc/frame"]
    n_bad = sum(v for k, v in counts.items() if k.startswith(("invalid_", "bad_mocap_")))
    n_raw = sum(1 for lt, _ in garbage if lt == LINKTYPE_RAW)
    n_mocap = sum(1 for lt, _ in garbage if lt == LINKTYPE_USER1)
    assert (
        n_bad
        + (got["/hrc/frame"] - want["frames"])
        + (got["/hrc/control"] - want["control"])
        + (got["/hrc/mocap"] - want["mocap"])
        == n_raw + n_mocap
    )
    assert counts["records"] == sum(want.values()) + len(garbage)


@pytest.mark.parametrize("n", [0, 1])
def test_an_empty_or_tiny_capture_gives_a_valid_log(tmp_path: Path, n: int) -> None:
    cap = tmp_path / "e.pcapng"
    with PcapngWriter(cap, (LINKTYPE_USER0,)) as w:
        for k in range(n):
            w.write(CaptureRecord(T0 + k, LINKTYPE_USER0, b"\x01"))
    counts = capture_to_mcap(cap, tmp_path / "e.mcap")
    (_summary, _), msgs = read_mcap(tmp_path / "e.mcap")
    assert msgs == [] and counts["records"] == n


# -- the human daemon -------------------------------------------------------------------------


def test_human_daemon_logs_every_frame_it_builds(tmp_path: Path) -> None:
    from hrc.human.config import load_human_config  # noqa: PLC0415
    from hrc.human.daemon import HumanDaemon  # noqa: PLC0415

    cfg_path = tmp_path / "human.toml"
    cfg_path.write_text(
        f'[network]\nbind_host = "127.0.0.1"\nbind_port = {free_port()}\n'
        '[glove]\nkind = "sim"\nseed = 2\n[mocap]\nkind = "sim"\nseed = 2\n'
        '[taps]\nmcap_path = "human.mcap"\n',
        encoding="utf-8",
    )

    async def scenario() -> HumanDaemon:
        d = HumanDaemon(load_human_config(cfg_path))
        task = asyncio.create_task(d.run())
        await asyncio.wait_for(d.ready.wait(), 30)
        await async_wait_until(  # until the emulated glove has streamed a while
            lambda: d.builder.counters["frames"] >= 40, what="40 frames"
        )
        d.stop()
        await asyncio.wait_for(task, 30)
        return d

    d = asyncio.run(asyncio.wait_for(scenario(), 60))
    (summary, meta), msgs = read_mcap(tmp_path / "human.mcap")
    frames = [b for t, _, b in sorted(msgs, key=lambda m: m[1]) if t == "/hrc/frame"]
    assert len(frames) == d.builder.counters["frames"] >= 40
    assert [f["seq"] for f in frames] == list(range(1, len(frames) + 1))
    assert {f["session_id"] for f in frames} == {d.session_id}
    assert meta["hrc"]["role"] == "human" and meta["session"]["id"] == f"{d.session_id:08x}"
    check_schemas(summary, msgs)
    assert d.status_counters()["tap_mcap_dropped"] == 0
