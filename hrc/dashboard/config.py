"""``[dashboard]``: the live dashboard's address and rates, in both daemons' configs.

Sans-IO and shared by ``hrc.human.config`` and ``hrc.robot.config`` so both
daemons validate the same keys the same way.
"""

from __future__ import annotations

import dataclasses
import ipaddress
import math
from dataclasses import dataclass
from typing import Final

from hrc.errors import ConfigError

#: Longest history a stream keeps (CSV export reaches back this far at most).
MAX_HISTORY_S: Final[float] = 3600.0


def parse_bind(text: str) -> tuple[str, int]:
    """``"HOST:PORT"`` (``[::1]:8080`` for IPv6) as ``(host, port)``; port 0 = any free port."""
    host, sep, port = text.rpartition(":")
    host = host.removeprefix("[").removesuffix("]")
    if not sep or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ValueError(f"bind must be HOST:PORT (port 0..65535), got {text!r}")
    try:
        ipaddress.ip_address(host)
    except ValueError:
        raise ValueError(f"bind host must be an IP address, got {host!r} in {text!r}") from None
    return host, int(port)


@dataclass(frozen=True, slots=True)
class DashboardConfig:
    """The live dashboard (docs/dashboard.md); off unless enabled."""

    enabled: bool = False
    bind: str = "127.0.0.1:8080"
    #: Pushes to the browser per second (the display rate, not the data rate).
    display_hz: float = 10.0
    #: Most points per stream and second sent to the browser (decimated above it).
    points_hz: float = 50.0
    #: History kept per stream, for the graphs and the CSV export.
    history_s: float = 600.0

    def __post_init__(self) -> None:
        parse_bind(self.bind)
        for name, lo, hi in (("display_hz", 0.5, 60.0), ("points_hz", 1.0, 1000.0)):
            v = getattr(self, name)
            if not (math.isfinite(v) and lo <= v <= hi):
                raise ValueError(f"{name} must be in [{lo:g}, {hi:g}], got {v}")
        if not 10.0 <= self.history_s <= MAX_HISTORY_S:
            raise ValueError(
                f"history_s must be in [10, {MAX_HISTORY_S:g}] seconds, got {self.history_s}"
            )

    def address(self) -> tuple[str, int]:
        return parse_bind(self.bind)


def enable_at(config: DashboardConfig, bind: str) -> DashboardConfig:
    """``--dashboard ADDR``: ``config`` enabled at ``bind`` (``ConfigError`` if malformed)."""
    try:
        return dataclasses.replace(config, enabled=True, bind=bind)
    except ValueError as exc:
        raise ConfigError(str(exc), key="--dashboard") from None
