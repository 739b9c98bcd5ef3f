"""Explanations (hrc.robot.explain): the haptic scale, records from the decoders,
the explanation CONTROL codec (whole, truncated, mutated, under hypothesis), the
JSON-lines log, ``hrc-robot explain`` on loopback, and the daemon's frame path."""

from __future__ import annotations

import asyncio
import io
import json
import math
import socket
from pathlib import Path

import pytest
from conftest import async_wait_until, free_port, udp_bound
from hypothesis import given, settings
from hypothesis import strategies as st

from hrc.errors import DecodeError, TransportError
from hrc.robot.config import load_robot_config
from hrc.robot.explain import (
    Explainer,
    ExplanationRecord,
    ExplanationSender,
    JsonLinesLog,
    normalise_pressures,
    pressure_colour,
    read_log,
)
from hrc.robot.intent.build import save_model
from hrc.robot.intent.decision import DecisionPolicy
from hrc.robot.intent.gep_decoder import GepDecoder, grammar_for
from hrc.robot.intent.model_spec import ModelSpec
from hrc.wire import ControlDatagram, Explanation, Ping, decode_datagram, encode_control
from hrc.wire.constants import CONTROL_MAX_SIZE

HZ = 87.0
DT = 1 / HZ
CLASSES = ("stand", "wave", "grab")


def test_pressure_colour_is_linear_green_to_red() -> None:
    assert pressure_colour(0.0) == "#00ff00"
    assert pressure_colour(1.0) == "#ff0000"
    assert pressure_colour(0.5) == "#808000"
    assert pressure_colour(0.25) == "#40bf00"
    assert pressure_colour(-3) == "#00ff00" and pressure_colour(7) == "#ff0000"
    assert pressure_colour(math.nan) == "#ff0000"  # unknown is shown as the alarm end
    assert normalise_pressures((0, 100, 200, 300, 50), 200.0) == (0.0, 0.5, 1.0, 1.0, 0.25)
    with pytest.raises(ValueError, match="max_pressure"):
        normalise_pressures((1,), 0.0)


def _run(ex: Explainer, dec: GepDecoder | DecisionPolicy, rows: list[tuple[float, ...]]):
    recs = []
    for i, p in enumerate(rows):
        d = dec.feed(i * DT, p)
        ex.observe(p, (10, 20, 30, 40, 255), dec)
        if d is not None:
            recs.append(ex.decision(d, dec))
    return recs


def test_gep_decision_record_has_parse_history_next_and_haptics() -> None:
    rows = [(0.96, 0.02, 0.02)] * 87 + [(0.03, 0.94, 0.03)] * 40
    ex = Explainer(CLASSES, max_pressure=200.0, decoder="gep")
    (rec,) = _run(ex, GepDecoder(), rows)
    assert rec.event == "decision" and rec.gesture == "wave" and rec.n == 1
    assert rec.parse == ("stand", "wave")
    assert max(rec.next, key=rec.next.__getitem__) == "stand"  # a stand follows a gesture
    assert len(rec.history) == 24 and rec.history[-1] == rec.prob >= 0.8
    assert rec.history[0] < 0.5  # the rise from the stand is in the window
    assert rec.pressure == (0.05, 0.1, 0.15, 0.2, 1.0)
    assert rec.colour[-1] == "#ff0000" and rec.colour[0] == pressure_colour(0.05)
    assert "p(wave | frames, grammar)" in rec.reason
    assert rec.rejected == ()


def test_ungrammatical_alternative_is_named(tmp_path: Path) -> None:
    g = tmp_path / "wave_only.pcfg"
    g.write_text(
        "%classes stand wave grab\nS -> C [1.0]\nC -> C 'wave' 'stand' [0.5] | 'stand' [0.5]\n",
        encoding="utf-8",
    )
    rows = [(0.96, 0.02, 0.02)] * 87 + [(0.05, 0.35, 0.6)] * 4 + [(0.03, 0.9, 0.07)] * 30
    ex = Explainer(CLASSES, decoder="gep")
    recs = _run(ex, GepDecoder(grammar_for(str(g), CLASSES)), rows)
    assert [r.gesture for r in recs] == ["wave"]
    assert len(recs[0].rejected) == 1
    assert recs[0].rejected[0].startswith("grab (model 0.60): ungrammatical after [stand")


def test_threshold_decision_record_and_actions() -> None:
    rows = [(0.96, 0.02, 0.02)] * 50 + [(0.2, 0.1, 0.7)] * 3 + [(0.03, 0.94, 0.03)] * 20
    ex = Explainer(CLASSES, decoder="threshold")
    (rec,) = _run(ex, DecisionPolicy(0.75), rows)
    assert rec.parse == () and rec.next == {}
    assert rec.rejected == ("grab (model 0.70): not held as long",)
    act = ex.action(rec.t_s, "wave", "wave response", "decision #1")
    done = ex.done(rec.t_s, "wave", "completed")
    assert (act.n, done.n) == (2, 3)
    assert act.pressure == normalise_pressures((10, 20, 30, 40, 255), 255.0)
    assert "-> wave response" in act.line() and "completed" in done.line()
    with pytest.raises(ValueError, match="event"):
        ExplanationRecord(event="guess", t_s=0.0, n=1)


def _roundtrip(rec: ExplanationRecord) -> tuple[bytes, ExplanationRecord]:
    data = ExplanationSender(session_id=5).datagram(rec)
    d = decode_datagram(data)
    assert isinstance(d, ControlDatagram) and isinstance(d.message, Explanation)
    return data, ExplanationRecord.from_message(d.message)


texts = st.text(max_size=400)
numbers = st.floats(-1e6, 1e6, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(
    rec=st.builds(
        ExplanationRecord,
        event=st.sampled_from(["decision", "action", "done"]),
        t_s=st.floats(0, 1e9, allow_nan=False),
        n=st.integers(0, 2**64 - 1),
        decoder=texts,
        gesture=texts,
        prob=st.floats(0, 1),
        history=st.lists(st.floats(0, 1), max_size=100).map(tuple),
        parse=st.lists(texts, max_size=40).map(tuple),
        next=st.dictionaries(st.text(max_size=40), numbers, max_size=20),
        action=texts,
        reason=texts,
        rejected=st.lists(texts, max_size=10).map(tuple),
        pressure=st.lists(st.floats(0, 1), max_size=10).map(tuple),
        colour=st.lists(st.sampled_from(["#00ff00", "#ff0000"]), max_size=10).map(tuple),
    )
)
def test_any_record_fits_one_datagram_and_decodes(rec: ExplanationRecord) -> None:
    data, back = _roundtrip(rec)
    assert len(data) <= CONTROL_MAX_SIZE
    assert back.event == rec.event and back.n == rec.n
    assert math.isclose(back.t_s, rec.t_s, abs_tol=1e-4)
    # Capped from the end that matters: the newest history, the latest parse symbols.
    assert back.history == tuple(round(v, 3) for v in rec.history[-len(back.history) :]) or (
        not back.history
    )
    assert len(back.history) <= 24 and len(back.parse) <= 12 and len(back.rejected) <= 3
    assert all(len(s.encode()) <= 160 for s in (back.reason, back.action, *back.rejected))


def test_codec_rejects_truncated_and_mutated_explanations() -> None:
    rec = ExplanationRecord(
        event="decision", t_s=1.5, n=1, gesture="wave", history=(0.1, 0.9), pressure=(0.5,) * 5
    )
    data, back = _roundtrip(rec)
    assert back == rec
    for k in range(len(data)):
        with pytest.raises(DecodeError):
            decode_datagram(data[:k])
    with pytest.raises(ValueError, match="finite"):
        encode_control(ControlDatagram(1, 1, Explanation("decision", 1.0, 1, history=(math.inf,))))


@settings(max_examples=200, deadline=None)
@given(st.data())
def test_mutated_datagrams_raise_decode_error_only(data: st.DataObject) -> None:
    rec = ExplanationRecord(event="action", t_s=2.0, n=4, action="wave", colour=("#ff0000",))
    raw = bytearray(ExplanationSender().datagram(rec))
    for _ in range(data.draw(st.integers(1, 4))):
        raw[data.draw(st.integers(0, len(raw) - 1))] = data.draw(st.integers(0, 255))
    try:
        d = decode_datagram(bytes(raw))
    except DecodeError:
        return  # the one error a damaged datagram may raise
    assert isinstance(d, ControlDatagram)  # a flip the CRC cannot see would still decode


def test_sender_numbers_datagrams() -> None:
    s = ExplanationSender(session_id=77)
    rec = ExplanationRecord(event="done", t_s=0.0, n=1)
    seqs = []
    for _ in range(3):
        d = decode_datagram(s.datagram(rec))
        assert isinstance(d, ControlDatagram) and d.session_id == 77
        seqs.append(d.seq)
    assert seqs == [1, 2, 3]


def test_json_lines_log_roundtrip_and_errors(tmp_path: Path) -> None:
    p = tmp_path / "explain.jsonl"
    log = JsonLinesLog(p)
    recs = [
        ExplanationRecord(event="decision", t_s=1.0, n=1, gesture="wave", next={"stand": 1.0}),
        ExplanationRecord(event="action", t_s=1.0, n=2, action="wave response"),
    ]
    for r in recs:
        log.write(r)
    log.close()
    assert read_log(p) == recs
    assert json.loads(p.read_text().splitlines()[0])["next"] == {"stand": 1.0}
    with pytest.raises(TransportError, match="explanation log"):
        JsonLinesLog(tmp_path / "no" / "such" / "dir" / "x.jsonl")




@pytest.mark.parametrize("as_json", [False, True])
def test_explain_cli_follows_records_and_ignores_the_rest(as_json: bool) -> None:
    from hrc.cli.robot_explain import follow  # noqa: PLC0415

    port = free_port()
    out = io.StringIO()
    sender = ExplanationSender(session_id=9)
    recs = [
        ExplanationRecord(event="decision", t_s=3.0, n=1, gesture="grab", prob=0.9),
        ExplanationRecord(event="action", t_s=3.0, n=2, action="grab response"),
    ]

    async def go():
        task = asyncio.create_task(
            follow("127.0.0.1", port, out, as_json=as_json, seconds=60.0, count=2)
        )
        await async_wait_until(lambda: udp_bound(port), what="explain to listen")
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.sendto(b"garbage", ("127.0.0.1", port))
            s.sendto(
                encode_control(ControlDatagram(1, 1, Ping(id=1, t1_ns=2))), ("127.0.0.1", port)
            )
            for r in recs:
                s.sendto(sender.datagram(r), ("127.0.0.1", port))
        return await task

    counts = asyncio.run(go())
    assert counts["records"] == 2 and counts["other"] == 1
    assert sum(v for k, v in counts.items() if k.startswith("invalid_")) == 1
    lines = out.getvalue().splitlines()
    assert len(lines) == 2
    if as_json:
        assert [json.loads(x)["n"] for x in lines] == [1, 2]
        assert json.loads(lines[0])["session_id"] == 9
    else:
        assert "grab p=0.90" in lines[0] and "-> grab response" in lines[1]


# ------------------------------------------------------------ the daemon's frame path


def test_daemon_writes_and_sends_explanations(tmp_path: Path) -> None:
    """Frames through RobotDaemon._on_frame with the GEP decoder and no response
    configured: one decision and one action record, in the log and on the wire."""
    from hrc.robot.daemon import RobotDaemon  # noqa: PLC0415
    from hrc.robot.receiver import AcceptedFrame  # noqa: PLC0415
    from hrc.wire import FrameDatagram  # noqa: PLC0415
    from tests.test_learn_evaluate import oracle_weights  # noqa: PLC0415

    save_model(
        tmp_path / "oracle.onnx", oracle_weights(), ModelSpec(layers=(2,), max_pressure=20.0)
    )
    port = free_port()
    cfg_path = tmp_path / "robot.toml"
    cfg_path.write_text(
        f"""
[intent]
model = "oracle.onnx"
decoder = "gep"

[explain]
log = "explain.jsonl"
send_to = ["127.0.0.1:{port}"]
""",
        encoding="utf-8",
    )
    cfg = load_robot_config(cfg_path)
    daemon = RobotDaemon(cfg)
    sent: list[tuple[bytes, tuple[str, int]]] = []

    class _Transport:
        def sendto(self, data: bytes, addr: tuple[str, int]) -> None:
            sent.append((data, addr))

    daemon._transport = _Transport()  # type: ignore[assignment]
    for i in range(200):
        wave = 1.0 <= i * DT < 2.0
        frame = FrameDatagram(
            session_id=3,
            seq=i + 1,
            t_send_ns=0,
            t_glove_ns=round(i * DT * 1e9),
            t_mocap_ns=0,
            mocap_frame=0,
            glove_counter=i & 0xFF,
            pressures=(10 if wave else 0, 0, 0, 0, 5),
        )
        daemon._on_frame(AcceptedFrame(frame, 0, i == 0, 0))
    daemon.explain_log.close()  # type: ignore[union-attr]
    recs = read_log(tmp_path / "explain.jsonl")
    assert [(r.event, r.gesture) for r in recs] == [("decision", "wave"), ("action", "wave")]
    assert recs[0].decoder == "gep" and recs[0].parse == ("stand", "wave")
    assert recs[0].pressure == (0.5, 0.0, 0.0, 0.0, 0.25)  # by the model's max_pressure 20
    assert recs[1].action == "none"
    assert [a for _, a in sent] == [("127.0.0.1", port)] * 2
    got = [decode_datagram(d).message for d, _ in sent]
    assert [m.event for m in got if isinstance(m, Explanation)] == ["decision", "action"]
