"""sd_notify(3) without libsystemd: one datagram to ``$NOTIFY_SOCKET``.

systemd passes a ``Type=notify`` service the address of an AF_UNIX datagram
socket in ``$NOTIFY_SOCKET`` (a path, or ``@name`` for the abstract
namespace). The service sends newline-separated ``KEY=value`` assignments:
``READY=1`` once it serves, ``STATUS=...`` a one-line summary shown by
``systemctl status``, ``STOPPING=1`` on shutdown and ``WATCHDOG=1`` at least
every ``$WATCHDOG_USEC`` (only if ``$WATCHDOG_PID`` is unset or is this
process). Outside systemd every call is a no-op; a send that fails is counted
and logged once, never raised: supervision must not take the daemon down.
"""

from __future__ import annotations

import asyncio
import logging
import os
import socket
import time
from collections.abc import Callable, Mapping
from typing import Final

log = logging.getLogger("hrc.ops.sdnotify")

#: Feed the watchdog this many times per timeout: one late wake-up is not a kill.
PINGS_PER_TIMEOUT: Final[int] = 3
#: STATUS= lines are refreshed at most this often (systemd keeps only the last).
STATUS_EVERY_S: Final[float] = 2.0
_MAX_STATUS: Final[int] = 400


def socket_address(raw: str) -> str:
    """``$NOTIFY_SOCKET`` as a ``sendto`` address; ``@x`` is the abstract ``\\0x``.

    Raises ``ValueError`` for what this module cannot reach (``vsock:``, a
    relative path, an empty or over-long name).
    """
    if raw.startswith("@") and len(raw) > 1:
        addr = "\0" + raw[1:]
    elif raw.startswith("/"):
        addr = raw
    else:
        raise ValueError(f"unsupported NOTIFY_SOCKET {raw!r} (an absolute path or @abstract)")
    if len(addr.encode()) > 107:  # sockaddr_un.sun_path is 108 bytes with the NUL
        raise ValueError(f"NOTIFY_SOCKET is longer than 107 bytes: {raw!r}")
    return addr


def watchdog_interval(env: Mapping[str, str] | None = None, pid: int | None = None) -> float | None:
    """The watchdog timeout in seconds, or None when it is off or meant for another process.

    As ``sd_watchdog_enabled(3)``: ``$WATCHDOG_USEC`` must be a positive integer,
    and ``$WATCHDOG_PID``, when set, must be this process (a child that
    inherited the environment must not feed its parent's watchdog).
    """
    env = os.environ if env is None else env
    raw = env.get("WATCHDOG_USEC", "")
    try:
        usec = int(raw)
    except ValueError:
        return None
    if usec <= 0:
        return None
    wpid = env.get("WATCHDOG_PID", "")
    if wpid:
        try:
            if int(wpid) != (os.getpid() if pid is None else pid):
                return None
        except ValueError:
            return None
    return usec / 1e6


def format_message(fields: Mapping[str, str]) -> bytes:
    """``KEY=value`` lines; a value is made one line (a newline would start a new key)."""
    lines = []
    for key, value in fields.items():
        one = " ".join(str(value).splitlines())
        if key == "STATUS" and len(one) > _MAX_STATUS:
            one = one[: _MAX_STATUS - 3] + "..."
        lines.append(f"{key}={one}")
    return ("\n".join(lines) + "\n").encode("utf-8", "replace")


class Notifier:
    """A daemon's link to systemd; every method is a cheap no-op outside it."""

    def __init__(
        self,
        address: str | None,
        watchdog_s: float | None = None,
        *,
        status_every_s: float = STATUS_EVERY_S,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.address = address
        self.watchdog_s = watchdog_s
        self.status_every_s = status_every_s
        self.clock = clock
        self.counters: dict[str, int] = {"sent": 0, "send_errors": 0, "dropped": 0, "watchdog": 0}
        self._sock: socket.socket | None = None
        self._warned = False
        self._next_ping = 0.0
        self._next_status = 0.0
        self._last_status = ""

    @classmethod
    def from_env(cls, env: Mapping[str, str] | None = None) -> Notifier:
        """From ``$NOTIFY_SOCKET`` / ``$WATCHDOG_USEC`` / ``$WATCHDOG_PID``."""
        env = os.environ if env is None else env
        raw = env.get("NOTIFY_SOCKET", "")
        address: str | None = None
        if raw:
            try:
                address = socket_address(raw)
            except ValueError as exc:
                log.warning("systemd notification disabled: %s", exc)
        return cls(address, watchdog_interval(env) if address else None)

    @property
    def enabled(self) -> bool:
        return self.address is not None

    @property
    def ping_period_s(self) -> float:
        """How often the supervised loop should call ``tick``."""
        if self.watchdog_s is None:
            return self.status_every_s
        return min(self.status_every_s, self.watchdog_s / PINGS_PER_TIMEOUT)

    def send(self, fields: Mapping[str, str]) -> bool:
        """One datagram; True when it was sent."""
        if self.address is None or not fields:
            return False
        try:
            if self._sock is None:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
                # Never block the supervised loop on a busy manager: a full queue drops.
                self._sock.setblocking(False)
            self._sock.sendto(format_message(fields), self.address)
        except BlockingIOError:
            self.counters["dropped"] += 1
            return False
        except OSError as exc:
            self.counters["send_errors"] += 1
            if not self._warned:  # once: a vanished socket would otherwise log every tick
                self._warned = True
                log.warning("sd_notify to %r failed: %s", self.address, exc)
            return False
        self.counters["sent"] += 1
        return True

    def ready(self, status: str = "") -> bool:
        fields = {"READY": "1"}
        if status:
            fields["STATUS"] = status
            self._last_status = status
        return self.send(fields)

    def status(self, text: str) -> bool:
        self._last_status = text
        return self.send({"STATUS": text})

    def stopping(self, status: str = "stopping") -> bool:
        return self.send({"STOPPING": "1", "STATUS": status})

    def watchdog(self) -> bool:
        ok = self.send({"WATCHDOG": "1"})
        if ok:
            self.counters["watchdog"] += 1
        return ok

    def tick(self, *, healthy: bool, status: Callable[[], str]) -> None:
        """Call from the loop being supervised, as often as it likes.

        Feeds the watchdog every ``ping_period_s`` while ``healthy``; refreshes
        STATUS every ``status_every_s`` when it changed. An unhealthy loop
        simply stops feeding: systemd's ``WatchdogSec=`` then fires.
        """
        if self.address is None:
            return
        now = self.clock()
        fields: dict[str, str] = {}
        if healthy and self.watchdog_s is not None and now >= self._next_ping:
            fields["WATCHDOG"] = "1"
            self._next_ping = now + self.ping_period_s
        if now >= self._next_status:
            text = status()
            if text != self._last_status:
                fields["STATUS"] = text
                self._last_status = text
            self._next_status = now + self.status_every_s
        if fields and self.send(fields) and "WATCHDOG" in fields:
            self.counters["watchdog"] += 1

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None


def notify(fields: Mapping[str, str], env: Mapping[str, str] | None = None) -> bool:
    """One-shot ``sd_notify``: ``notify({"READY": "1"})``; False outside systemd."""
    n = Notifier.from_env(env)
    try:
        return n.send(fields)
    finally:
        n.close()


async def keepalive(
    notifier: Notifier,
    status: Callable[[], str],
    healthy: Callable[[], bool] = lambda: True,
) -> None:
    """Feed the watchdog from an asyncio loop: a blocked loop stops feeding it."""
    if not notifier.enabled:
        return
    while True:
        notifier.tick(healthy=healthy(), status=status)
        await asyncio.sleep(notifier.ping_period_s)


__all__ = [
    "Notifier",
    "format_message",
    "keepalive",
    "notify",
    "socket_address",
    "watchdog_interval",
]
