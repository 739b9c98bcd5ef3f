"""Lab Streaming Layer outlets (``--lsl``; the ``lsl`` extra, pylsl with its liblsl).

The human daemon (and ``hrc-robot record``) publishes the glove and the
fingertips; the robot daemon its intent probabilities, decisions and the joint
commands its servo loop ran. Every stream has a stable ``source_id`` (so
LabRecorder reconnects to a restarted daemon), channel labels, units and types
after the XDF meta-data conventions, and a nominal rate. Timestamps are on
LSL's clock (``local_clock()``): the event's own monotonic time (a glove read,
a mocap frame, a servo grid tick) mapped onto it, less ``[taps]
lsl_latency_ms``; an event whose time is not on this host's monotonic clock
(a replayed capture) is stamped when it is pushed. docs/ecosystem.md lists the
streams.
"""

from __future__ import annotations

import json
import math
import time
from typing import Any, Final

from hrc import __version__
from hrc.fingers import FINGERS
from hrc.taps.base import CommandEvent, DecisionEvent, TapContext, ThreadedTap, require
from hrc.taps.config import TapsConfig
from hrc.taps.records import AXES, JOINTS
from hrc.wire import FrameDatagram, FrameFlags, MarkerState
from hrc.wire.observe import decode_body

#: The thesis glove firmware's rate; the measured rate is in status.
GLOVE_RATE_HZ: Final[float] = 87.0
#: An event this far from LSL's clock is not on it (a replay): stamp it on push.
MAX_CLOCK_GAP_S: Final[float] = 60.0
ROLES_WITH_HAND: Final[tuple[str, ...]] = ("human", "record")


def _describe(info: Any, channels: list[dict[str, str]], ctx: TapContext, **extra: str) -> None:
    desc = info.desc()
    desc.append_child_value("manufacturer", "hrc")
    desc.append_child_value("version", __version__)
    desc.append_child_value("role", ctx.role)
    for k, v in extra.items():
        desc.append_child_value(k, v)
    chans = desc.append_child("channels")
    for ch in channels:
        c = chans.append_child("channel")
        for k, v in ch.items():
            c.append_child_value(k, v)


class LslTap(ThreadedTap):
    """LSL outlets for one daemon; pushes happen on the writer thread."""

    name = "lsl"

    def __init__(self, ctx: TapContext, cfg: TapsConfig, *, maxsize: int) -> None:
        super().__init__(maxsize=maxsize)
        self.pylsl = require("pylsl", "lsl")
        self.ctx = ctx
        self.latency_s = cfg.lsl_latency_ms / 1e3
        prefix = cfg.lsl_source_id or f"hrc-{ctx.role}-{ctx.who}"
        # LSL's clock minus the monotonic clock (0 on Linux, where both are CLOCK_MONOTONIC).
        self._offset_s = float(self.pylsl.local_clock()) - time.monotonic_ns() / 1e9
        self.outlets: dict[str, Any] = {}
        self.source_ids: dict[str, str] = {}
        self._last_mocap: int | None = None
        if ctx.role in ROLES_WITH_HAND:
            self._open_hand(prefix)
        if ctx.role == "robot":
            self._open_robot(prefix)
        self.start()

    def _outlet(
        self,
        key: str,
        prefix: str,
        stream: tuple[str, str, int, float, int],
        channels: list[dict[str, str]],
        **extra: str,
    ) -> None:
        pl = self.pylsl
        name, kind, n, rate, fmt = stream
        sid = f"{prefix}-{key}"
        info = pl.StreamInfo(f"hrc {self.ctx.who} {name}", kind, n, rate, fmt, sid)
        _describe(info, channels, self.ctx, **extra)
        self.outlets[key] = pl.StreamOutlet(info)
        self.source_ids[key] = sid

    def _open_hand(self, prefix: str) -> None:
        pl = self.pylsl
        glove_rate = self.ctx.glove_rate_hz or GLOVE_RATE_HZ
        self._outlet(
            "glove",
            prefix,
            ("glove", "Pressure", len(FINGERS), glove_rate, pl.cf_int16),
            [{"label": f, "unit": "raw", "type": "Pressure", "finger": f} for f in FINGERS],
            range="0..255 (FSR reading; docs/glove.md)",
        )
        mocap_rate = self.ctx.mocap_rate_hz or pl.IRREGULAR_RATE
        self._outlet(
            "fingertips",
            prefix,
            ("fingertips", "MoCap", 3 * len(FINGERS), mocap_rate, pl.cf_float32),
            [
                {
                    "label": f"{f}_{a.upper()}",
                    "marker": f,
                    "type": f"Position{a.upper()}",
                    "unit": "millimeters",
                }
                for f in FINGERS
                for a in AXES
            ],
            frame="table (docs/mocap.md); NaN: marker lost",
        )

    def _open_robot(self, prefix: str) -> None:
        pl = self.pylsl
        fmt32 = pl.cf_float32
        classes = self.ctx.classes or ("stand", "wave", "grab")
        self._outlet(
            "intent",
            prefix,
            ("intent", "Probabilities", len(classes), GLOVE_RATE_HZ, pl.cf_float32),
            [{"label": c, "unit": "probability", "type": "Probability"} for c in classes],
        )
        self._outlet(
            "decisions",
            prefix,
            ("decisions", "Markers", 1, pl.IRREGULAR_RATE, pl.cf_string),
            [{"label": "decision", "type": "Marker", "format": "JSON"}],
        )
        self._outlet(
            "commands",
            prefix,
            ("joint commands", "JointCommand", len(JOINTS), self.ctx.command_rate_hz, fmt32),
            [
                {
                    "label": j,
                    "unit": "normalized" if j == "gripper" else "radians",
                    "type": "JointPosition",
                }
                for j in JOINTS
            ],
            gripper="xArm gripper position 0..850",
        )

    # -- time --------------------------------------------------------------------

    def stamp(self, t_ns: int) -> float:
        """LSL time of monotonic ``t_ns``, less the configured latency."""
        now = float(self.pylsl.local_clock())
        t = t_ns / 1e9 + self._offset_s
        if not math.isfinite(t) or abs(t - now) > MAX_CLOCK_GAP_S:
            t = now
        return t - self.latency_s

    # -- the writer thread -------------------------------------------------------

    def handle(self, kind: str, t_ns: int, payload: Any) -> None:
        out = self.outlets
        if kind == "frame" and "glove" in out:
            f = decode_body(payload)  # verified by the daemon already (CRC or MAC)
            if not isinstance(f, FrameDatagram):
                return
            out["glove"].push_sample(list(f.pressures), self.stamp(f.t_glove_ns))
            if f.flags & FrameFlags.MOCAP_NONE or f.mocap_frame == self._last_mocap:
                return  # one sample per mocap frame, not per FRAME that repeats it
            self._last_mocap = f.mocap_frame
            pos = [
                math.nan if f.marker_states[i] == MarkerState.LOST else f.positions[3 * i + k]
                for i in range(len(FINGERS))
                for k in range(3)
            ]
            out["fingertips"].push_sample(pos, self.stamp(f.t_mocap_ns))
        elif kind == "intent" and "intent" in out:
            out["intent"].push_sample(list(payload), self.stamp(t_ns))
        elif kind == "decision" and "decisions" in out:
            d: DecisionEvent = payload
            text = json.dumps(
                {"gesture": d.gesture, "t_s": d.t_s, "reason": d.reason, "probs": list(d.probs)}
            )
            out["decisions"].push_sample([text], self.stamp(t_ns))
        elif kind == "command" and "commands" in out:
            ev: CommandEvent = payload
            if ev.rows_sent:
                stamps = [self.stamp(t) for t in ev.row_times_ns().tolist()]
                out["commands"].push_chunk(ev.rows[: ev.rows_sent], stamps)

    def finish(self) -> None:
        self.outlets.clear()  # dropping an outlet unpublishes it
