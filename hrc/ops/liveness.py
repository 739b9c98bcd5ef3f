"""Is the robot daemon's servo path alive? What decides ``WATCHDOG=1`` (sans-IO).

The robot daemon feeds systemd's watchdog from its supervision loop, and only
while the servo process is alive: its heartbeats are fresh and, while a
response runs, its tick count advances. The heartbeats come from a thread of
the servo process, so a servo loop stuck in a command while that thread still
beats is caught by the tick count. An arm error reported by a live servo
process is a *reported* fault (the daemon says so in STATUS, refuses triggers,
and waits for SIGHUP): the watchdog stays fed. A servo process that died or
went silent is not: the watchdog fires and systemd restarts the daemon.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class ServoLiveness:
    """``update`` once per supervision pass; ``""`` = alive, else why not."""

    #: A running response whose tick count stands still this long is stuck.
    stall_s: float = 1.0
    _ticks: int | None = field(default=None, init=False)
    _progress_at: float | None = field(default=None, init=False)
    reason: str = field(default="", init=False)

    def update(
        self,
        now_s: float,
        *,
        process_alive: bool,
        heartbeat_fresh: bool,
        running: bool,
        ticks: object,
    ) -> str:
        count = ticks if isinstance(ticks, int) and not isinstance(ticks, bool) else None
        if count != self._ticks or not running or self._progress_at is None:
            self._progress_at = now_s
        self._ticks = count
        if not process_alive:
            self.reason = "servo process exited"
        elif not heartbeat_fresh:
            self.reason = "servo process heartbeat stale"
        elif running and now_s - self._progress_at > self.stall_s:
            self.reason = f"servo loop has not ticked for {now_s - self._progress_at:.1f} s"
        else:
            self.reason = ""
        return self.reason


__all__ = ["ServoLiveness"]
