"""The taps' base: events, the Tap protocol, and a tap behind a writer thread.

See :mod:`hrc.taps` for what the taps are; the implementations build on
:class:`ThreadedTap` here (and import nothing from :mod:`hrc.taps` itself).
"""

from __future__ import annotations

import logging
import queue
import socket
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Final, Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from hrc.errors import ConfigError

log = logging.getLogger("hrc.taps")

#: Event kinds, in the order of the Tap methods.
KINDS: Final[tuple[str, ...]] = (
    "frame",
    "intent",
    "decision",
    "explanation",
    "command",
    "servo_stats",
    "joints",
)
_CLOSE: Final = object()


@dataclass(frozen=True, slots=True)
class TapContext:
    """What every tap is told when it opens: who publishes, and what is in it."""

    #: "human", "robot", "record" (hrc-robot record) or "capture" (capture-to-mcap).
    role: str
    #: This daemon's name (keys, stream names); "" = the host name.
    name: str = ""
    #: The intent model's classes, in the order of its probabilities.
    classes: tuple[str, ...] = ()
    glove_rate_hz: float = 0.0
    mocap_rate_hz: float = 0.0
    #: The servo loop's rate (joint commands).
    command_rate_hz: float = 250.0
    #: Session metadata: section -> key -> text (config, model, versions).
    metadata: Mapping[str, Mapping[str, str]] = field(default_factory=dict)

    @property
    def who(self) -> str:
        return self.name or socket.gethostname().split(".")[0] or "hrc"


@dataclass(frozen=True, slots=True)
class DecisionEvent:
    """A decision of the intent decoder."""

    t_s: float
    gesture: str
    reason: str
    probs: tuple[float, ...]


@dataclass(frozen=True, slots=True)
class CommandEvent:
    """A trajectory run by the servo process: the rows handed to it and how the run
    ended (``hrc.robot.servo.loop.RunResult``). Row ``i`` was commanded on the
    servo grid at ``t0_ns + (approach_ticks + i) * period_ns`` (later by any
    ``skipped_ticks`` of a stall before it)."""

    gesture: str
    rows: npt.NDArray[np.float64]
    period_ns: int
    rows_sent: int
    approach_ticks: int
    t0_ns: int
    skipped_ticks: int = 0
    stopped: bool = False
    arm_error: int = 0
    duration_ns: int = 0

    def row_times_ns(self) -> npt.NDArray[np.int64]:
        """The grid time of each row that was sent."""
        k = np.arange(self.rows_sent, dtype=np.int64) + self.approach_ticks
        return self.t0_ns + k * np.int64(self.period_ns)


@runtime_checkable
class Tap(Protocol):
    """One consumer of the daemon's events; every method returns at once."""

    def frame(self, t_ns: int, data: bytes) -> None: ...
    def intent(self, t_ns: int, probs: tuple[float, ...]) -> None: ...
    def decision(self, t_ns: int, event: DecisionEvent) -> None: ...
    def explanation(self, t_ns: int, record: Any) -> None: ...
    def command(self, t_ns: int, event: CommandEvent) -> None: ...
    def servo_stats(self, t_ns: int, stats: Mapping[str, Any]) -> None: ...
    def joints(self, t_ns: int, q: Sequence[float]) -> None: ...
    def close(self) -> None: ...


def as_mapping(record: Any) -> dict[str, Any]:
    """An explanation record (``hrc.robot.explain.ExplanationRecord``) or a mapping."""
    if isinstance(record, Mapping):
        return dict(record)
    as_dict = getattr(record, "as_dict", None)
    if callable(as_dict):
        out = as_dict()
        if isinstance(out, dict):
            return out
    raise TypeError(f"not an explanation record: {type(record).__name__}")


class ThreadedTap:
    """A tap whose work runs on its own thread, behind a bounded queue.

    Subclasses implement ``handle(kind, t_ns, payload)`` (on the writer thread)
    and ``finish()`` (on the writer thread, once, after the last event).
    """

    name = "tap"

    def __init__(self, *, maxsize: int) -> None:
        self._q: queue.Queue[Any] = queue.Queue(maxsize=maxsize)
        self.counters: dict[str, int] = {"events": 0, "written": 0, "dropped": 0, "errors": 0}
        self._warned: set[str] = set()
        self._closed = False
        self._thread = threading.Thread(target=self._run, name=f"tap-{self.name}", daemon=True)

    def start(self) -> None:
        self._thread.start()

    # -- the caller's side: O(1), never blocks ------------------------------------

    def _put(self, kind: str, t_ns: int, payload: Any) -> None:
        if self._closed:
            return
        self.counters["events"] += 1
        try:
            self._q.put_nowait((kind, t_ns, payload))
        except queue.Full:
            self.counters["dropped"] += 1

    def frame(self, t_ns: int, data: bytes) -> None:
        self._put("frame", t_ns, data)

    def intent(self, t_ns: int, probs: tuple[float, ...]) -> None:
        self._put("intent", t_ns, probs)

    def decision(self, t_ns: int, event: DecisionEvent) -> None:
        self._put("decision", t_ns, event)

    def explanation(self, t_ns: int, record: Any) -> None:
        self._put("explanation", t_ns, record)

    def command(self, t_ns: int, event: CommandEvent) -> None:
        self._put("command", t_ns, event)

    def servo_stats(self, t_ns: int, stats: Mapping[str, Any]) -> None:
        self._put("servo_stats", t_ns, stats)

    def joints(self, t_ns: int, q: Sequence[float]) -> None:
        self._put("joints", t_ns, q)

    def close(self, timeout_s: float = 10.0) -> None:
        """Write what is queued, then finish (flush the file, close the session)."""
        if self._closed:
            return
        self._closed = True
        if not self._thread.is_alive():
            self._finish_safely()
            return
        while True:  # the sentinel must get in even when the queue is full
            try:
                self._q.put(_CLOSE, timeout=0.1)
                break
            except queue.Full:
                if not self._thread.is_alive():
                    break
        self._thread.join(timeout_s)

    # -- the writer thread --------------------------------------------------------

    def _run(self) -> None:
        while True:
            item = self._q.get()
            if item is _CLOSE:
                break
            kind, t_ns, payload = item
            try:
                self.handle(kind, t_ns, payload)
            except Exception as exc:  # a tap must never take the daemon down  # noqa: BLE001
                self.counters["errors"] += 1
                if kind not in self._warned:
                    self._warned.add(kind)
                    log.warning("%s tap: %s event failed: %s", self.name, kind, exc)
            else:
                self.counters["written"] += 1
        self._finish_safely()

    def _finish_safely(self) -> None:
        try:
            self.finish()
        except Exception as exc:  # noqa: BLE001
            self.counters["errors"] += 1
            log.warning("%s tap: closing failed: %s", self.name, exc)

    def handle(self, kind: str, t_ns: int, payload: Any) -> None:
        raise NotImplementedError

    def finish(self) -> None:
        """Called once on the writer thread after the last event."""


def require(module: str, extra: str) -> Any:
    """Import ``module`` for a tap, or a ConfigError naming the extra to install."""
    import importlib  # noqa: PLC0415

    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise ConfigError(
            f"the {extra} tap needs {module} (pip install 'hrc[{extra}]'): {exc}"
        ) from exc
    except OSError as exc:  # pylsl without a loadable liblsl
        raise ConfigError(f"the {extra} tap cannot load {module}: {exc}") from exc


def wall_offset_ns() -> int:
    """Wall-clock minus monotonic now: monotonic ns + this = Unix ns (as captures use)."""
    return time.time_ns() - time.monotonic_ns()
