"""``[dashboard]``: the live dashboard's address and rates, in both daemons' configs.

Sans-IO and shared by ``hrc.human.config`` and ``hrc.robot.config`` so both
daemons validate the same keys the same way.
"""

from __future__ import annotations

import dataclasses
import ipaddress
import math
from dataclasses import dataclass, field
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

    enabled: bool = field(default=False, metadata={"doc": "serve the dashboard"})
    bind: str = field(
        default="127.0.0.1:8080",
        metadata={"doc": "HTTP address `HOST:PORT` (`[::1]:8080`; port 0: any free port)"},
    )
    display_hz: float = field(
        default=10.0,
        metadata={"doc": "pushes to the browser per second (the display rate), in [0.5, 60]"},
    )
    points_hz: float = field(
        default=50.0,
        metadata={"doc": "most points per stream and second sent to a browser (decimated above)"},
    )
    history_s: float = field(
        default=600.0,
        metadata={"doc": "history kept per stream for the graphs and CSV export, in [10, 3600]"},
    )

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
