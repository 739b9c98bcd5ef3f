"""The servo loop in its own OS process, supervised over a Pipe.

The parent sends trajectories, stop requests and heartbeats; the child sends
results, stats and heartbeats back. The child stops the arm and exits when the
parent goes away: pipe EOF, a changed ``os.getppid()``, or no heartbeat within
``parent_timeout_s``. A dead parent must never leave an arm moving.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from hrc.errors import TransportError
from hrc.robot.arm.base import Arm
from hrc.robot.servo.clock import realtime_setup
from hrc.robot.servo.limits import JointLimits
from hrc.robot.servo.loop import ServoLoop
from hrc.robot.servo.stats import ServoStats


@dataclass(frozen=True)
class ServoProcessConfig:
    """Timing and scheduling of the servo process."""

    limits: JointLimits = field(default_factory=JointLimits)
    period_ns: int = 4_000_000
    heartbeat_s: float = 0.1
    parent_timeout_s: float = 0.5
    realtime: bool = False
    priority: int = 80
    cpu: int | None = None


def _watchdog(
    conn: Connection,
    send_lock: threading.Lock,
    cfg: ServoProcessConfig,
    jobs: queue.Queue[Any],
    stop: threading.Event,
    *,
    stats: ServoStats,
) -> None:
    """Reads the parent's messages; on any sign of its death, stops everything."""
    parent = os.getppid()
    last_seen = time.monotonic()
    next_beat = 0.0
    while True:
        now = time.monotonic()
        if os.getppid() != parent or now - last_seen > cfg.parent_timeout_s:
            break
        if now >= next_beat:
            with send_lock:
                try:
                    conn.send(("heartbeat", stats.snapshot()))
                except (OSError, EOFError):
                    break
            next_beat = now + cfg.heartbeat_s
        try:
            if not conn.poll(cfg.heartbeat_s / 2):
                continue
            msg = conn.recv()
        except (OSError, EOFError):
            break
        last_seen = time.monotonic()
        if msg[0] in ("trajectory", "recover"):
            jobs.put(msg)
        elif msg[0] == "stop":
            stop.set()
        elif msg[0] == "exit":
            break
    stop.set()
    jobs.put(None)


def _child_main(conn: Connection, arm_factory: Callable[[], Arm], cfg: ServoProcessConfig) -> None:
    rt = realtime_setup(cfg.priority, cfg.cpu) if cfg.realtime else {}
    arm = arm_factory()
    try:
        arm.connect()
    except Exception as exc:  # reported to the parent, which raises it  # noqa: BLE001
        with contextlib.suppress(OSError, EOFError):
            conn.send(("failed", f"{type(exc).__name__}: {exc}"))
        arm.close()
        return
    stats = ServoStats()
    loop = ServoLoop(arm, cfg.limits, cfg.period_ns, stats)
    send_lock = threading.Lock()
    jobs: queue.Queue[Any] = queue.Queue()
    stop = threading.Event()
    dog = threading.Thread(
        target=_watchdog,
        args=(conn, send_lock, cfg, jobs, stop),
        kwargs={"stats": stats},
        daemon=True,
    )
    conn.send(("ready", rt))  # before the watchdog's first heartbeat
    dog.start()
    try:
        while True:
            job = jobs.get()
            if job is None:
                break
            if job[0] == "recover":
                reply: tuple[Any, ...] = _recover(arm)
            else:
                stop.clear()
                reply = ("result", loop.run_trajectory(np.asarray(job[1]), stop_event=stop))
            with send_lock:
                try:
                    conn.send(reply)
                except (OSError, EOFError):
                    break
    finally:
        arm.stop()
        arm.close()


def _recover(arm: Arm) -> tuple[str, tuple[int, str]]:
    """Run the arm's recovery sequence; reply with the error code left (0 = ok)."""
    try:
        arm.recover()
    except Exception as exc:  # reported, never fatal to the servo process  # noqa: BLE001
        return ("recovered", (arm.error_code or -1, f"{type(exc).__name__}: {exc}"))
    return ("recovered", (arm.error_code, ""))


class ServoProcess:
    """Parent-side handle: start, send trajectories, receive results and stats."""

    def __init__(
        self, arm_factory: Callable[[], Arm], config: ServoProcessConfig | None = None
    ) -> None:
        self.config = config or ServoProcessConfig()
        ctx = mp.get_context("spawn")  # no forked copies of the parent's threads
        self._conn, child = ctx.Pipe()
        self.process = ctx.Process(
            target=_child_main, args=(child, arm_factory, self.config), daemon=True
        )
        self.last_heartbeat = 0.0
        self.last_stats: dict[str, object] = {}
        self.results: list[Any] = []
        self.recoveries: list[tuple[int, str]] = []
        self.realtime: dict[str, bool | str] = {}

    def start(self, timeout_s: float = 30.0) -> None:
        """Start the child and wait until its arm is connected."""
        self.process.start()
        if not self._conn.poll(timeout_s):
            raise TimeoutError("servo process did not start")
        kind, payload = self._conn.recv()
        if kind == "failed":
            self.process.join(5.0)
            raise TransportError(f"servo process: arm did not connect: {payload}")
        self.realtime = payload

    def send_trajectory(self, traj: np.ndarray[Any, Any]) -> None:
        self._conn.send(("trajectory", np.asarray(traj, dtype=np.float64)))

    def stop_motion(self) -> None:
        self._conn.send(("stop",))

    def recover(self) -> None:
        """Ask for the arm's recovery sequence; the answer lands in ``recoveries``."""
        self._conn.send(("recover",))

    def heartbeat(self) -> None:
        """Call at least every ``heartbeat_s``; also drains the child's messages."""
        self._conn.send(("heartbeat",))
        while self._conn.poll():
            kind, payload = self._conn.recv()
            if kind == "heartbeat":
                self.last_heartbeat = time.monotonic()
                self.last_stats = payload
            elif kind == "result":
                self.results.append(payload)
            elif kind == "recovered":
                self.recoveries.append(payload)

    def child_alive(self) -> bool:
        return time.monotonic() - self.last_heartbeat < self.config.parent_timeout_s

    def close(self, timeout_s: float = 5.0) -> None:
        with contextlib.suppress(OSError, EOFError):
            self._conn.send(("exit",))
        self.process.join(timeout_s)
        if self.process.is_alive():
            self.process.kill()
            self.process.join()
        self._conn.close()
