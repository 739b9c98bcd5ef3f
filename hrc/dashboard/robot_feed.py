"""The robot daemon's side of the dashboard: what its frame path and its
supervision put into the hub, and the panel state polled at the display rate.

``on_frame`` runs once per accepted FRAME and only appends rows (pressures,
fingertips, model probabilities, the GEP posterior); ``on_explain`` and
``on_trajectory`` run per decision or response; ``poll`` (display rate) reads
counters the daemon keeps anyway (receiver, clock sync, servo heartbeats) and
turns them into the link and servo streams and the panel state. The daemon is
duck-typed (``hrc.robot.daemon.RobotDaemon``) so this module never imports it.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any, Final

import numpy as np
import numpy.typing as npt

from hrc.dashboard.hub import Hub
from hrc.fingers import FINGERS
from hrc.robot.explain import ExplanationRecord, normalise_pressures, pressure_colour
from hrc.robot.promp import ProMP
from hrc.robot.receiver import AcceptedFrame

#: Streams are sized for this many FRAMEs a second (the glove sends ~87).
FRAME_RATE_HZ: Final[float] = 150.0
#: Points of a response's trajectory sent to the page (decimated from 250 Hz).
TRAJECTORY_POINTS: Final[int] = 300
#: Joints drawn in the servo panel (the gripper has its own scale).
N_JOINTS: Final[int] = 6

PRESSURE_COLUMNS: Final = ("seq", "t_glove_s", *FINGERS)
FINGERTIP_COLUMNS: Final = (
    *(f"{f}_{a}" for f in FINGERS for a in "xyz"),
    *(f"{f}_state" for f in FINGERS),
)
LINK_COLUMNS: Final = (
    "frames_hz",
    "frames",
    "lost",
    "loss_pct",
    "dropped",
    "latency_ms",
    "clock_offset_ms",
    "rtt_ms",
)
SERVO_COLUMNS: Final = (
    "ticks",
    "deadline_misses",
    "stalls",
    "skipped_ticks",
    "period_error_p50_us",
    "period_error_p99_us",
    "period_error_max_us",
    "lateness_p99_us",
)


def _num(d: Any, *keys: str) -> float:
    for k in keys:
        if not isinstance(d, dict) or k not in d:
            return float("nan")
        d = d[k]
    return float(d) if isinstance(d, int | float) else float("nan")


class RobotFeed:
    """Hub streams and panel state of one ``RobotDaemon`` (module docstring)."""

    side = "robot"

    def __init__(self, daemon: Any, *, history_s: float = 600.0, display_hz: float = 10.0) -> None:
        self.daemon = daemon
        spec = daemon.model.spec
        self.classes: tuple[str, ...] = tuple(spec.classes)
        self.max_pressure = float(spec.max_pressure)
        ic = daemon.config.intent
        self.decoder: str = ic.decoder
        if ic.decoder == "gep":
            self.threshold = float(ic.commit_prob)
        else:
            self.threshold = float(ic.threshold if ic.threshold is not None else spec.threshold)
        self.hub = Hub(history_s=history_s)
        h = self.hub
        self.pressure = h.add_stream("pressure", PRESSURE_COLUMNS, rate_hz=FRAME_RATE_HZ)
        self.fingertips = h.add_stream("fingertips", FINGERTIP_COLUMNS, rate_hz=FRAME_RATE_HZ)
        self.intent = h.add_stream("intent", self.classes, rate_hz=FRAME_RATE_HZ)
        self.posterior = (
            h.add_stream("posterior", self.classes, rate_hz=FRAME_RATE_HZ)
            if self.decoder == "gep"
            else None
        )
        self.decisions = h.add_stream("decisions", ("t_glove_s", "class", "prob"), rate_hz=2.0)
        self.link = h.add_stream("link", LINK_COLUMNS, rate_hz=display_hz)
        self.servo = h.add_stream("servo", SERVO_COLUMNS, rate_hz=display_hz)
        # Unix time of a monotonic ns stamp: one offset, taken once.
        self._epoch_s = time.time() - time.monotonic()
        self._last: AcceptedFrame | None = None
        self._prev: tuple[float, int, int] | None = None  # (t, frames, lost) at the last poll
        self._trajectory: dict[str, Any] | None = None
        self._explanation: dict[str, Any] | None = None

    # -- per frame: rows only ----------------------------------------------------------

    def on_frame(self, acc: AcceptedFrame, probs: npt.ArrayLike) -> None:
        """One accepted FRAME and the model's probabilities for it (O(1))."""
        f = acc.frame
        t = self._epoch_s + acc.recv_ns * 1e-9
        self.pressure.append(t, (f.seq, f.t_glove_ns * 1e-9, *f.pressures))
        self.fingertips.append(t, (*f.positions, *f.marker_states))
        self.intent.append(t, probs)
        if self.posterior is not None:
            post = self.daemon.policy.posterior
            if len(post) == len(self.classes):
                self.posterior.append(t, post)
        self._last = acc

    # -- per decision / response -------------------------------------------------------

    def on_explain(self, record: ExplanationRecord) -> None:
        now = time.time()
        d = record.as_dict()
        self.hub.event(now, "explanation", d)
        self._explanation = d
        if record.event == "decision" and record.gesture in self.classes:
            k = self.classes.index(record.gesture)
            self.decisions.append(now, (record.t_s, k, record.prob))

    def on_trajectory(self, gesture: str, traj: npt.NDArray[np.float64], promp: ProMP) -> None:
        """A response handed to the servo process: its rows, and the ProMP's mean
        and ±2σ band, decimated for the servo panel."""
        dt = self.daemon.config.servo.period_ms / 1e3
        n = len(traj)
        idx = np.unique(np.linspace(0, n - 1, min(n, TRAJECTORY_POINTS)).round().astype(np.int64))
        mean = promp.mean_trajectory(dt=dt)
        std = promp.std_trajectory(dt=dt)
        k = min(N_JOINTS, traj.shape[1])

        def pick(a: npt.NDArray[np.float64]) -> list[list[float]]:
            rows: list[list[float]] = a[np.minimum(idx, len(a) - 1), :k].tolist()
            return rows

        self._trajectory = {
            "gesture": gesture,
            "t_start": time.time(),
            "duration_s": n * dt,
            "t": (idx * dt).tolist(),
            "commanded": pick(traj),
            "mean": pick(mean),
            "std": pick(std),
        }

    # -- display rate --------------------------------------------------------------------

    def poll(self, now_s: float) -> None:
        d = self.daemon
        st = d.status()
        frames, lost = int(st["frames"]), int(st["lost"])
        rate = loss = float("nan")
        if self._prev is not None:
            t0, f0, l0 = self._prev
            if now_s > t0:
                rate = (frames - f0) / (now_s - t0)
            got, missed = frames - f0, lost - l0
            loss = 100.0 * missed / (got + missed) if got + missed > 0 else 0.0
        self._prev = (now_s, frames, lost)
        latency = float("nan")
        if self._last is not None:
            sent = d.subscription.clock.to_robot_ns(self._last.frame.t_send_ns)
            if sent is not None:
                latency = (self._last.recv_ns - sent) / 1e6
        ms = 1e-6
        offset = st["clock_offset_ns"] * ms if st["clock_offset_ns"] is not None else float("nan")
        rtt = st["rtt_ns"] * ms if st["rtt_ns"] is not None else float("nan")
        dropped = sum(int(v) for v in st["dropped"].values())
        self.link.append(now_s, (rate, frames, lost, loss, dropped, latency, offset, rtt))
        sv = st["servo"] if isinstance(st["servo"], dict) else {}
        self.servo.append(
            now_s,
            (
                _num(sv, "ticks"),
                _num(sv, "deadline_misses"),
                _num(sv, "stalls"),
                _num(sv, "skipped_ticks"),
                _num(sv, "period_error_us", "p50"),
                _num(sv, "period_error_us", "p99"),
                _num(sv, "period_error_us", "max"),
                _num(sv, "lateness_us", "p99"),
            ),
        )
        self.hub.state = {
            "status": {k: v for k, v in st.items() if k != "servo"},
            "servo": sv,
            "intent": {
                "classes": list(self.classes),
                "decoder": self.decoder,
                "threshold": self.threshold,
                **self._gep(),
            },
            "haptic": self._haptic(),
            "explanation": self._explanation,
            "trajectory": self._trajectory,
            "running": bool(st["running"]),
        }

    def _gep(self) -> dict[str, Any]:
        state = getattr(self.daemon.policy, "state", None)
        if self.decoder != "gep" or state is None:
            return {"parse": [], "next": {}}
        nxt = state.next_symbol(self.daemon.policy.grammar.classes)
        return {"parse": list(state.prefix), "next": dict(nxt)}

    def _haptic(self) -> dict[str, Any]:
        p: Sequence[int] = self._last.frame.pressures if self._last is not None else (0,) * 5
        levels = normalise_pressures(p, self.max_pressure)
        return {
            "fingers": list(FINGERS),
            "pressure": list(levels),
            "colour": [pressure_colour(v) for v in levels],
        }

    def capture_path(self) -> str | None:
        return None  # the robot daemon records no session capture
