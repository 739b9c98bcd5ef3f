"""The human daemon's side of the dashboard: glove pressures, fingertips, extra
sensors, link health.

``on_glove`` / ``on_mocap`` / ``on_sensor`` run on the daemon's data paths and
only append rows; ``poll`` (display rate) reads ``status_counters()``, which
the daemon keeps anyway. The daemon is duck-typed (``hrc.human.daemon``).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any, Final

from hrc.dashboard.hub import Hub, Stream
from hrc.fingers import FINGERS
from hrc.glove.message import GloveFrame
from hrc.human.sensors import BleSensorConfig
from hrc.mocap.sample import MocapSample

#: Streams are sized for this many rows a second (glove ~87 Hz, mocap 100-200 Hz).
GLOVE_RATE_HZ: Final[float] = 150.0
MOCAP_RATE_HZ: Final[float] = 250.0
PRESSURE_COLUMNS: Final = (*FINGERS, "missed")
FINGERTIP_COLUMNS: Final = (
    *(f"{f}_{a}" for f in FINGERS for a in "xyz"),
    *(f"{f}_state" for f in FINGERS),
)
LINK_COLUMNS: Final = (
    "glove_hz",
    "mocap_hz",
    "subscribers",
    "datagrams_sent",
    "send_errors",
    "send_latency_p99_us",
    "glove_age_s",
    "mocap_age_s",
)


class HumanFeed:
    """Hub streams and panel state of one ``HumanDaemon`` (module docstring)."""

    side = "human"

    def __init__(
        self,
        daemon: Any,
        sensors: Sequence[BleSensorConfig] = (),
        *,
        history_s: float = 600.0,
        display_hz: float = 10.0,
    ) -> None:
        self.daemon = daemon
        self.hub = Hub(history_s=history_s)
        h = self.hub
        self.pressure = h.add_stream("pressure", PRESSURE_COLUMNS, rate_hz=GLOVE_RATE_HZ)
        self.fingertips = h.add_stream("fingertips", FINGERTIP_COLUMNS, rate_hz=MOCAP_RATE_HZ)
        self.sensors: dict[str, Stream] = {}
        for s in sensors:
            # Notifications may come faster than a polled rate; size for 50 Hz at least.
            rate = max(50.0, s.rate_hz or 0.0)
            self.sensors[s.id] = h.add_stream(
                f"sensor.{s.id}", s.values, rate_hz=rate, unit=",".join(s.units)
            )
        self.link = h.add_stream("link", LINK_COLUMNS, rate_hz=display_hz)
        self._epoch_s = time.time() - time.monotonic()

    def _unix(self, mono_ns: int) -> float:
        return self._epoch_s + mono_ns * 1e-9

    def on_glove(self, frame: GloveFrame, t_ns: int) -> None:
        self.pressure.append(self._unix(t_ns), (*frame.pressures, frame.missed))

    def on_mocap(self, sample: MocapSample) -> None:
        self.fingertips.append(self._unix(sample.t_ns), (*sample.positions, *sample.states))

    def on_sensor(self, sensor_id: str, t_ns: int, values: Sequence[float]) -> None:
        stream = self.sensors.get(sensor_id)
        if stream is not None:
            stream.append(self._unix(t_ns), values)

    def poll(self, now_s: float) -> None:
        c = self.daemon.status_counters()

        def num(k: str) -> float:
            v = c.get(k)
            ok = isinstance(v, int | float) and not isinstance(v, bool)
            return float(v) if ok else float("nan")

        self.link.append(
            now_s,
            (
                num("glove_rate_hz"),
                num("mocap_rate_hz"),
                num("subscribers"),
                num("datagrams_sent"),
                num("send_errors"),
                num("send_latency_p99_us"),
                num("glove_age_s"),
                num("mocap_age_s"),
            ),
        )
        self.hub.state = {"status": c}

    def capture_path(self) -> str | None:
        cap = self.daemon.capture
        if cap is None:
            return None
        cap.flush()  # what was recorded so far, as whole blocks
        path: str = cap.path
        return path
