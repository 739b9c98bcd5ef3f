"""MCAP session logs: every event as a JSON message on its channel (Foxglove opens it).

:class:`McapLog` is the file (synchronous: ``hrc-robot capture-to-mcap`` writes
with it directly); :class:`McapTap` is the daemons' tap, the same log behind a
writer thread. Channels and their JSON Schemas are in :mod:`hrc.taps.records`;
each channel is registered when its first message arrives. ``log_time`` and
``publish_time`` are Unix ns (as in the session captures): the event's
monotonic time plus the offset measured when the log opened, which is written
in the ``hrc`` metadata record so the monotonic times can be recovered.
"""

from __future__ import annotations

import os
import platform
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import IO, Any

from mcap.writer import CompressionType, Writer

from hrc import __version__
from hrc.errors import TransportError
from hrc.taps.base import (
    CommandEvent,
    DecisionEvent,
    TapContext,
    ThreadedTap,
    as_mapping,
    wall_offset_ns,
)
from hrc.taps.records import (
    TOPICS,
    decision_message,
    dumps,
    frame_message,
    intent_message,
    joints_message,
    row_stats,
    schema_bytes,
)
from hrc.wire import FrameDatagram
from hrc.wire.observe import decode_body

PROFILE = ""  # JSON messages: no ROS profile


class McapLog:
    """An MCAP file of JSON messages on the ``/hrc/*`` channels."""

    def __init__(
        self,
        path: str | os.PathLike[str],
        ctx: TapContext,
        *,
        offset_ns: int,
        compression: CompressionType = CompressionType.ZSTD,
    ) -> None:
        self.path = Path(path)
        self.ctx = ctx
        self.offset_ns = offset_ns
        try:
            self._f: IO[bytes] = self.path.open("wb")
        except OSError as exc:
            why = exc.strerror or exc
            raise TransportError(f"cannot write MCAP log {self.path}: {why}") from exc
        self._w = Writer(self._f, compression=compression)
        self._w.start(profile=PROFILE, library=f"hrc {__version__}")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._seq: dict[str, int] = {}
        self.counts: dict[str, int] = {}
        self._closed = False
        self._w.add_metadata(
            "hrc",
            {
                "version": __version__,
                "role": ctx.role,
                "name": ctx.who,
                "classes": ",".join(ctx.classes),
                "python": platform.python_version(),
                "platform": sys.platform,
                "log_time": "Unix ns = the event's monotonic ns + monotonic_offset_ns",
                "monotonic_offset_ns": str(offset_ns),
            },
        )
        for section, values in ctx.metadata.items():
            self._w.add_metadata(section, {str(k): str(v) for k, v in values.items()})

    def _channel(self, topic: str) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            name = TOPICS[topic]
            sid = self._schemas.get(name)
            if sid is None:
                sid = self._w.register_schema(name, "jsonschema", schema_bytes(name))
                self._schemas[name] = sid
            cid = self._w.register_channel(topic, "json", sid, {"role": self.ctx.role})
            self._channels[topic] = cid
        return cid

    def write(self, topic: str, t_ns: int, message: Mapping[str, Any]) -> None:
        """``message`` on ``topic`` at monotonic ``t_ns`` (Unix ns when offset is 0)."""
        cid = self._channel(topic)
        seq = self._seq.get(topic, 0) + 1
        self._seq[topic] = seq
        t = max(0, int(t_ns) + self.offset_ns)
        self._w.add_message(cid, log_time=t, data=dumps(message), publish_time=t, sequence=seq)
        self.counts[topic] = self.counts.get(topic, 0) + 1

    # -- the daemons' events, as messages --------------------------------------------

    def frame(self, t_ns: int, data: bytes) -> None:
        # The daemon verified it (CRC or MAC) before the tap saw it: decode the body only.
        frame = decode_body(data)
        if isinstance(frame, FrameDatagram):
            self.write("/hrc/frame", t_ns, frame_message(frame))

    def command(self, t_ns: int, ev: CommandEvent) -> None:
        summary: dict[str, Any] = {
            "gesture": ev.gesture,
            "rows": len(ev.rows),
            "rows_sent": ev.rows_sent,
            "approach_ticks": ev.approach_ticks,
            "period_ns": ev.period_ns,
            "t0_ns": ev.t0_ns,
            "skipped_ticks": ev.skipped_ticks,
            "stopped": ev.stopped,
            "arm_error": ev.arm_error,
            "duration_ns": ev.duration_ns,
            **row_stats(ev.rows[: ev.rows_sent]),
        }
        self.write("/hrc/command", t_ns, summary)
        for i, t_row in enumerate(ev.row_times_ns().tolist()):
            self.write("/hrc/joint_command", t_row, joints_message(ev.rows[i], row=i))

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self._w.finish()  # type: ignore[no-untyped-call]
        finally:
            self._f.close()


class McapTap(ThreadedTap):
    """``--mcap FILE``: the daemon's events into an :class:`McapLog`, off the loop."""

    name = "mcap"

    def __init__(
        self,
        path: str | os.PathLike[str],
        ctx: TapContext,
        *,
        maxsize: int,
        offset_ns: int | None = None,
    ) -> None:
        super().__init__(maxsize=maxsize)

        self.ctx = ctx
        offset = wall_offset_ns() if offset_ns is None else offset_ns
        self.log = McapLog(path, ctx, offset_ns=offset)
        self.start()

    def handle(self, kind: str, t_ns: int, payload: Any) -> None:
        log = self.log
        if kind == "frame":
            log.frame(t_ns, payload)
        elif kind == "intent":
            log.write("/hrc/intent", t_ns, intent_message(self.ctx.classes, payload))
        elif kind == "decision":
            d: DecisionEvent = payload
            msg = decision_message(d.t_s, d.gesture, d.reason, self.ctx.classes, d.probs)
            log.write("/hrc/decision", t_ns, msg)
        elif kind == "explanation":
            log.write("/hrc/explanation", t_ns, as_mapping(payload))
        elif kind == "command":
            log.command(t_ns, payload)
        elif kind == "servo_stats":
            log.write("/hrc/servo_stats", t_ns, payload)
        elif kind == "joints":
            log.write("/hrc/joints", t_ns, joints_message(payload))

    def finish(self) -> None:
        self.log.close()
