"""Taps: the writer-thread contract (O(1) puts, drops and errors counted, close
flushes), [taps] configuration and CLI flags, and the JSON messages against
their own JSON Schemas (hypothesis over any FRAME)."""

from __future__ import annotations

import argparse
import json
import math
import threading
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import WAIT_S
from hypothesis import given
from hypothesis import strategies as st

from hrc.errors import ConfigError
from hrc.fingers import N_FINGERS
from hrc.human.config import load_human_config
from hrc.robot.config import load_robot_config
from hrc.taps import CommandEvent, TapContext, TapSet, ThreadedTap, open_taps
from hrc.taps.config import TapsConfig, add_tap_arguments, apply_tap_arguments
from hrc.taps.records import (
    SCHEMAS,
    TOPICS,
    clean,
    decision_message,
    dumps,
    frame_message,
    intent_message,
    joints_message,
)
from hrc.wire import FrameDatagram, FrameFlags, MarkerState, decode_frame, encode_frame


def conforms(value: Any, schema: dict[str, Any], path: str = "$") -> None:
    """A small JSON Schema check for the keywords the taps' schemas use."""
    types = schema.get("type")
    if types is not None:
        names = types if isinstance(types, list) else [types]
        ok = {
            "object": isinstance(value, dict),
            "array": isinstance(value, list),
            "string": isinstance(value, str),
            "boolean": isinstance(value, bool),
            "integer": isinstance(value, int) and not isinstance(value, bool),
            "number": isinstance(value, (int, float)) and not isinstance(value, bool),
            "null": value is None,
        }
        assert any(ok[n] for n in names), f"{path}: {value!r} is not {names}"
    if "enum" in schema:
        assert value in schema["enum"], f"{path}: {value!r} not in {schema['enum']}"
    if isinstance(value, dict):
        props = schema.get("properties", {})
        extra = schema.get("additionalProperties", True)
        for k, v in value.items():
            if k in props:
                conforms(v, props[k], f"{path}.{k}")
            elif extra is False:
                pytest.fail(f"{path}: unexpected key {k!r}")
            elif isinstance(extra, dict):
                conforms(v, extra, f"{path}.{k}")
    if isinstance(value, list) and "items" in schema:
        for i, v in enumerate(value):
            conforms(v, schema["items"], f"{path}[{i}]")


class Recorder(ThreadedTap):
    """A tap that keeps what its writer thread handled (and can be made slow or fail)."""

    name = "rec"

    def __init__(self, maxsize: int = 16, *, gate: threading.Event | None = None) -> None:
        super().__init__(maxsize=maxsize)
        self.seen: list[tuple[str, int, Any]] = []
        self.gate = gate
        self.finished = 0
        self.start()

    def handle(self, kind: str, t_ns: int, payload: Any) -> None:
        if self.gate is not None:
            self.gate.wait(5.0)
        if payload == "boom":
            raise RuntimeError("broken writer")
        self.seen.append((kind, t_ns, payload))

    def finish(self) -> None:
        self.finished += 1


# -- the writer-thread contract ----------------------------------------------------


def test_events_reach_the_writer_thread_in_order_and_close_flushes() -> None:
    tap = Recorder(maxsize=1000)
    taps = TapSet([tap])
    for i in range(200):
        taps.frame(i, bytes([i % 256]))
    taps.intent(7, np.array([0.25, 0.5, 0.25]))
    taps.close()
    assert [t for k, t, _ in tap.seen if k == "frame"] == list(range(200))
    assert tap.seen[-1] == ("intent", 7, (0.25, 0.5, 0.25))
    assert tap.counters["written"] == 201 and tap.counters["dropped"] == 0
    assert tap.finished == 1
    tap.close()  # idempotent
    assert tap.finished == 1


def test_intent_is_copied_before_the_model_reuses_its_buffer() -> None:
    tap = Recorder()
    taps = TapSet([tap])
    buf = np.array([0.1, 0.2, 0.7])
    taps.intent(1, buf)
    buf[:] = 0.0  # the next LSTM step overwrites the output buffer
    taps.close()
    assert tap.seen == [("intent", 1, (0.1, 0.2, 0.7))]


def test_a_full_queue_drops_and_counts_and_never_blocks() -> None:
    gate = threading.Event()
    tap = Recorder(maxsize=4, gate=gate)

    def produce() -> None:
        for i in range(100):
            tap.frame(i, b"x")

    caller = threading.Thread(target=produce)
    caller.start()
    caller.join(WAIT_S)
    # The caller finished while the writer is still held at its gate: it never waited.
    assert not caller.is_alive() and not gate.is_set()
    assert tap.counters["dropped"] >= 90
    assert tap.counters["events"] == 100
    gate.set()
    tap.close()
    assert tap.counters["written"] + tap.counters["dropped"] == 100


def test_a_failing_writer_is_counted_and_the_tap_goes_on() -> None:
    tap = Recorder()
    tap.explanation(1, "boom")
    tap.explanation(2, {"event": "done"})
    tap.close()
    assert tap.counters["errors"] == 1
    assert tap.seen == [("explanation", 2, {"event": "done"})]


def test_events_after_close_are_ignored() -> None:
    tap = Recorder()
    tap.close()
    tap.frame(1, b"late")
    assert tap.seen == [] and tap.counters["events"] == 0


def test_an_empty_tapset_is_false_and_does_nothing() -> None:
    taps = open_taps(TapsConfig(), TapContext(role="robot"))
    assert not taps
    taps.frame(1, b"")
    taps.intent(1, [0.5])
    assert taps.counters() == {}
    taps.close()


def test_command_rows_are_timed_on_the_servo_grid() -> None:
    rows = np.zeros((10, 7))
    ev = CommandEvent("wave", rows, 4_000_000, rows_sent=6, approach_ticks=3, t0_ns=1000)
    assert ev.row_times_ns().tolist() == [1000 + k * 4_000_000 for k in range(3, 9)]


# -- configuration --------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kw", "needle"),
    [
        ({"lsl_latency_ms": -1.0}, "lsl_latency_ms"),
        ({"lsl_latency_ms": math.nan}, "lsl_latency_ms"),
        ({"zenoh_connect": ("127.0.0.1:7447",)}, "not a zenoh endpoint"),
        ({"zenoh_listen": ("tcp/ 1",)}, "not a zenoh endpoint"),
        ({"zenoh_mode": "router"}, "zenoh_mode"),
        ({"zenoh_mode": "client"}, "needs a router"),
        ({"zenoh_prefix": "hrc/**"}, "zenoh_prefix"),
        ({"name": "a b"}, "name"),
        ({"queue": 0}, "queue"),
    ],
)
def test_bad_tap_settings_are_errors(kw: dict[str, Any], needle: str) -> None:
    with pytest.raises(ValueError, match=needle):
        TapsConfig(**kw)


def test_cli_flags_override_the_section() -> None:
    p = argparse.ArgumentParser()
    add_tap_arguments(p)
    args = p.parse_args(["--mcap", "x.mcap", "--lsl", "--zenoh", "tcp/127.0.0.1:7447"])
    cfg = apply_tap_arguments(TapsConfig(zenoh_connect=("tcp/10.0.0.1:7447",)), args)
    assert cfg.mcap_path == "x.mcap" and cfg.lsl
    assert cfg.zenoh_connect == ("tcp/10.0.0.1:7447", "tcp/127.0.0.1:7447")
    assert cfg.zenoh and cfg.any
    assert apply_tap_arguments(TapsConfig(), p.parse_args([])) == TapsConfig()
    with pytest.raises(ValueError, match="zenoh endpoint"):
        apply_tap_arguments(TapsConfig(), p.parse_args(["--zenoh", "nonsense"]))


def test_human_config_taps_section_resolves_the_mcap_path(tmp_path: Path) -> None:
    cfg = tmp_path / "human.toml"
    cfg.write_text(
        '[glove]\nkind = "sim"\n[mocap]\nkind = "none"\n'
        '[taps]\nmcap_path = "logs/session.mcap"\nlsl = true\nlsl_latency_ms = 12.5\n',
        encoding="utf-8",
    )
    with pytest.raises(ConfigError, match=r"taps\.mcap_path"):
        load_human_config(cfg)  # logs/ does not exist
    (tmp_path / "logs").mkdir()
    taps = load_human_config(cfg).taps
    assert taps.mcap_path == str(tmp_path / "logs" / "session.mcap")
    assert taps.lsl and taps.lsl_latency_ms == 12.5
    cfg.write_text(
        '[glove]\nkind = "sim"\n[mocap]\nkind = "none"\n[taps]\nzenoh_connect = ["x"]\n',
        encoding="utf-8",
    )
    with pytest.raises(ConfigError, match=r"taps\.zenoh_connect"):
        load_human_config(cfg)


def test_robot_config_taps_section(tmp_path: Path) -> None:
    cfg = tmp_path / "robot.toml"
    cfg.write_text(
        '[intent]\nmodel = "bundled:intent.onnx"\n'
        '[taps]\nmcap_path = "robot.mcap"\nzenoh_listen = ["tcp/127.0.0.1:7447"]\nname = "arm1"\n',
        encoding="utf-8",
    )
    taps = load_robot_config(cfg).taps
    assert taps.mcap_path == str((tmp_path / "robot.mcap").resolve())
    assert taps.zenoh_listen == ("tcp/127.0.0.1:7447",) and taps.name == "arm1"


def test_a_tap_that_cannot_open_is_a_clear_error(tmp_path: Path) -> None:
    from hrc.errors import TransportError  # noqa: PLC0415

    with pytest.raises(TransportError, match="cannot write MCAP log"):
        open_taps(TapsConfig(mcap_path=str(tmp_path / "no" / "x.mcap")), TapContext("robot"))


# -- messages and schemas ---------------------------------------------------------------

u32 = st.integers(0, 0xFFFFFFFF)
u64 = st.integers(0, 2**63)
f32 = st.floats(-1e6, 1e6, allow_nan=False, width=32)
frames = st.builds(
    FrameDatagram,
    session_id=st.integers(1, 0xFFFFFFFF),
    seq=u32,
    t_send_ns=u64,
    t_glove_ns=u64,
    t_mocap_ns=u64,
    mocap_frame=u32,
    glove_counter=u32,
    pressures=st.tuples(*[st.integers(0, 255)] * N_FINGERS),
    positions=st.tuples(*[f32] * (3 * N_FINGERS)),
    marker_states=st.tuples(*[st.sampled_from(list(MarkerState))] * N_FINGERS),
    flags=st.sampled_from([FrameFlags(v) for v in range(8)]),
    glove_missed=st.integers(0, 255),
)


@given(frames)
def test_any_frame_message_is_json_and_conforms(frame: FrameDatagram) -> None:
    f = decode_frame(encode_frame(frame))
    msg = json.loads(dumps(frame_message(f)))
    conforms(msg, SCHEMAS["hrc.Frame"])
    assert list(msg["pressure"].values()) == list(frame.pressures)
    assert msg["seq"] == frame.seq and msg["t_glove_ns"] == frame.t_glove_ns
    assert msg["fingertip"]["thumb"]["x"] == pytest.approx(f.positions[0])


@given(
    st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=1, max_size=6),
    st.text(max_size=20),
)
def test_probabilities_and_decisions_survive_any_float(probs: list[float], reason: str) -> None:
    classes = ["stand", "wave", "grab"]
    for name, msg in (
        ("hrc.Intent", intent_message(classes, probs)),
        ("hrc.Decision", decision_message(1.5, "wave", reason, classes, probs)),
        ("hrc.JointCommand", joints_message([*probs, 0.0], row=3)),
    ):
        back = json.loads(dumps(msg))  # never NaN in the JSON
        conforms(back, SCHEMAS[name])


def test_clean_turns_what_json_cannot_hold_into_null() -> None:
    got = clean({"a": (1.0, math.inf), "b": np.float32(2.5), "c": {"d": math.nan}, 3: True})
    assert got == {"a": [1.0, None], "b": 2.5, "c": {"d": None}, "3": True}


def test_every_topic_has_a_schema() -> None:
    assert set(TOPICS.values()) <= set(SCHEMAS)
