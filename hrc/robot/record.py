"""``hrc-robot record``: one demonstration, the human FRAMEs and the arm's joints.

Both sides are stamped with this host's monotonic clock: FRAMEs when they are
received (after validation by the daemon's own ``FrameReceiver``), joints
when they are read, on a 250 Hz absolute-deadline grid in a thread of their
own so a slow UDP burst never delays a joint sample. On a real xArm the arm is
moved by hand (manual mode); the sim backends follow a scripted motion.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Protocol

import numpy as np
import numpy.typing as npt

from hrc.demos.format import DemoMeta, Demonstration, frame_row
from hrc.errors import HrcError, TransportError
from hrc.robot.config import RobotNetworkConfig
from hrc.robot.receiver import FrameReceiver
from hrc.robot.servo.clock import sleep_until
from hrc.robot.subscription import SubscriptionClient
from hrc.robot.udp import StampedDatagrams
from hrc.taps import TapSet
from hrc.wire import ControlDatagram

log = logging.getLogger("hrc.robot.record")

FloatArray = npt.NDArray[np.float64]


class JointSource(Protocol):
    """What the recorder needs from an arm: 6 joints (rad) + gripper, now."""

    def joints(self) -> FloatArray: ...


class ScriptedMotion:
    """A scripted arm motion for rehearsals without an arm: holds the first row
    until ``start()`` + ``delay_s``, plays the rows at ``period_s``, holds the last."""

    def __init__(
        self,
        rows: npt.ArrayLike,
        *,
        delay_s: float = 0.0,
        period_s: float = 0.004,
        clock: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        self.rows = np.asarray(rows, dtype=np.float64)
        if self.rows.ndim != 2 or self.rows.shape[1] != 7 or len(self.rows) == 0:
            raise ValueError(f"a scripted motion needs (N, 7) rows, got {self.rows.shape}")
        if not np.all(np.isfinite(self.rows)):
            raise ValueError("a scripted motion must be finite")
        self.delay_ns = int(delay_s * 1e9)
        self.period_ns = int(period_s * 1e9)
        self._clock = clock
        self._t0: int | None = None

    def start(self) -> None:
        self._t0 = self._clock() + self.delay_ns

    def joints(self) -> FloatArray:
        k = 0 if self._t0 is None else (self._clock() - self._t0) // self.period_ns
        row: FloatArray = self.rows[int(min(max(k, 0), len(self.rows) - 1))].copy()
        return row


@dataclass
class JointSampler:
    """Reads ``source`` on ``t0 + k * period`` in a thread; a stalled read skips
    the missed deadlines (samples keep their true read time)."""

    source: JointSource
    period_ns: int = 4_000_000
    t_ns: list[int] = field(default_factory=list)
    q: list[FloatArray] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)
    #: Called with (t_ns, q) after each sample (the taps: O(1), never blocks).
    on_sample: Callable[[int, FloatArray], None] | None = None
    _stop: threading.Event = field(default_factory=threading.Event)
    _thread: threading.Thread | None = None

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="joint-sampler", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        period = self.period_ns
        t0 = time.monotonic_ns() + period
        k = 0
        while not self._stop.is_set():
            sleep_until(t0 + k * period)
            try:
                q = np.asarray(self.source.joints(), dtype=np.float64)
            except (HrcError, OSError) as exc:
                self.errors.append(str(exc))
                log.error("joint read failed: %s", exc)
                break
            self.t_ns.append(time.monotonic_ns())
            self.q.append(q)
            if self.on_sample is not None:
                self.on_sample(self.t_ns[-1], q)
            k = max(k + 1, (time.monotonic_ns() - t0) // period + 1)

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)


class DemoRecorder:
    """Subscribes to the human daemon and records until ``stop`` (or ``seconds``)."""

    def __init__(
        self,
        net: RobotNetworkConfig,
        source: JointSource,
        gesture: str,
        *,
        period_ns: int = 4_000_000,
        taps: TapSet | None = None,
    ) -> None:
        self.net = net
        #: --mcap / --lsl / --zenoh (docs/ecosystem.md): each FRAME as received.
        self.taps = taps or TapSet()
        self.human = (net.human_host, net.human_port)
        self.receiver = FrameReceiver(self.human, stale_ns=int(net.stale_ms * 1e6))
        self.subscription = SubscriptionClient(lease_ms=net.lease_ms)
        self.sampler = JointSampler(source, period_ns)
        if self.taps:
            self.sampler.on_sample = self._tap_joints
        self.gesture = gesture
        self.rows: list[list[float]] = []
        self.t_ns: list[int] = []
        self.stopping = asyncio.Event()
        self.ready = asyncio.Event()

    def on_datagram(self, data: bytes, addr: tuple[str, int], recv_ns: int) -> None:
        got = self.receiver.receive(data, addr, recv_ns)
        if got is None:
            return
        if isinstance(got, ControlDatagram):
            self.subscription.handle(got, recv_ns)
            return
        self.taps.frame(recv_ns, data)
        self.rows.append(frame_row(got.frame))
        self.t_ns.append(got.recv_ns)

    def _tap_joints(self, t_ns: int, q: FloatArray) -> None:
        self.taps.joints(t_ns, q.tolist())

    def stop(self) -> None:
        self.stopping.set()

    async def run(self, seconds: float | None = None) -> Demonstration:
        loop = asyncio.get_running_loop()
        try:
            transport, _ = await loop.create_datagram_endpoint(
                lambda: StampedDatagrams(self.on_datagram),
                local_addr=(self.net.bind_host, self.net.bind_port),
            )
        except OSError as exc:
            raise TransportError(f"cannot bind UDP: {exc.strerror or exc}") from exc
        start = getattr(self.sampler.source, "start", None)
        if callable(start):
            start()
        self.sampler.start()
        self.ready.set()
        end = None if seconds is None else time.monotonic() + seconds
        try:
            while not self.stopping.is_set() and (end is None or time.monotonic() < end):
                for data in self.subscription.due(time.monotonic_ns()):
                    transport.sendto(data, self.human)
                if self.sampler.errors:
                    break
                with contextlib.suppress(asyncio.TimeoutError):
                    await asyncio.wait_for(self.stopping.wait(), 0.05)
        finally:
            self.sampler.stop()
            transport.sendto(self.subscription.unsubscribe(), self.human)
            transport.close()
        if self.sampler.errors:
            raise TransportError(f"the arm stopped answering: {self.sampler.errors[0]}")
        return self.demonstration()

    def demonstration(self) -> Demonstration:
        if len(self.rows) < 2:
            raise HrcError(
                f"no demonstration: {len(self.rows)} FRAMEs from the human daemon at "
                f"{self.human[0]}:{self.human[1]} (is it running, and does it allow us?)"
            )
        if len(self.sampler.q) < 2:
            raise HrcError("no demonstration: fewer than two joint samples")
        h_t = np.asarray(self.t_ns, dtype=np.float64) / 1e9
        r_t = np.asarray(self.sampler.t_ns, dtype=np.float64) / 1e9
        meta = DemoMeta(
            gesture=self.gesture,
            human_rate_hz=round((len(h_t) - 1) / float(h_t[-1] - h_t[0]), 3),
            robot_rate_hz=round((len(r_t) - 1) / float(r_t[-1] - r_t[0]), 3),
            created=datetime.now(UTC).isoformat(timespec="seconds"),
            extra={"receiver": dict(self.receiver.counters)},
        )
        return Demonstration(
            meta,
            h_t,
            np.asarray(self.rows, dtype=np.float64),
            r_t,
            np.vstack(self.sampler.q),
            None,
        )
