"""``[taps]``: where the daemons also publish what they see (docs/ecosystem.md).

One section, the same in ``daemons/human.toml`` and ``daemons/robot.toml``:
an MCAP session log, Lab Streaming Layer outlets and a zenoh bridge, each off
unless asked for. ``add_tap_arguments`` / ``apply_tap_arguments`` give every
command that runs a daemon the same ``--mcap FILE``, ``--lsl`` and
``--zenoh ENDPOINT`` flags, which override the section.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import re
from dataclasses import dataclass, field
from typing import Final

#: Queued events per tap before new ones are dropped (and counted).
DEFAULT_QUEUE: Final[int] = 8192
MAX_QUEUE: Final[int] = 1 << 20
#: A zenoh endpoint: ``tcp/HOST:PORT``, ``udp/HOST:PORT``, ``quic/...`` (no spaces).
_ENDPOINT_RE: Final = re.compile(r"^(tcp|udp|tls|quic|ws|unixsock-stream)/\S+$")
#: A zenoh key chunk: no wildcards or separators, so the keys stay literal.
_CHUNK_RE: Final = re.compile(r"^[A-Za-z0-9_.\-]+$")


def _doc(text: str, unit: str = "") -> dict[str, str]:
    return {"doc": text, "unit": unit} if unit else {"doc": text}


def check_endpoint(endpoint: str) -> str:
    """``endpoint`` if it is a zenoh locator such as ``tcp/127.0.0.1:7447``."""
    if not _ENDPOINT_RE.match(endpoint):
        raise ValueError(f"{endpoint!r} is not a zenoh endpoint such as tcp/127.0.0.1:7447")
    return endpoint


@dataclass(frozen=True, slots=True)
class TapsConfig:
    """Optional taps: MCAP log, LSL outlets, zenoh bridge; none block the daemon."""

    mcap_path: str | None = field(
        default=None,
        metadata=_doc("write every frame, decision and explanation to this MCAP file (Foxglove)"),
    )
    lsl: bool = field(
        default=False, metadata=_doc("publish Lab Streaming Layer outlets (`lsl` extra, pylsl)")
    )
    lsl_source_id: str = field(
        default="",
        metadata=_doc('stable LSL `source_id` prefix; `""`: `hrc-<role>-<name>`'),
    )
    lsl_latency_ms: float = field(
        default=0.0,
        metadata=_doc(
            "measured transport latency before a read (e.g. Bluetooth), subtracted from"
            " LSL timestamps"
        ),
    )
    zenoh_connect: tuple[str, ...] = field(
        default=(),
        metadata=_doc("zenoh endpoints to connect to, e.g. `tcp/10.0.0.2:7447` (`zenoh` extra)"),
    )
    zenoh_listen: tuple[str, ...] = field(
        default=(),
        metadata=_doc("zenoh endpoints to listen on, e.g. `tcp/0.0.0.0:7447`"),
    )
    zenoh_mode: str = field(default="peer", metadata=_doc("zenoh session mode: peer or client"))
    zenoh_scouting: bool = field(
        default=False,
        metadata=_doc("find other zenoh peers by multicast scouting (off: only the endpoints)"),
    )
    zenoh_lossless: bool = field(
        default=False,
        metadata=_doc(
            "a slow subscriber slows the tap's writer thread instead of losing samples inside"
            " zenoh; what the writer then cannot take is counted in `tap_zenoh_dropped`"
            " (the daemon never waits either way)"
        ),
    )
    zenoh_prefix: str = field(default="hrc", metadata=_doc("first chunk of every zenoh key"))
    zenoh_frames: bool = field(
        default=True,
        metadata=_doc("republish FRAMEs on `<prefix>/<session>/frame` (decisions always)"),
    )
    name: str = field(
        default="",
        metadata=_doc('this daemon\'s name in keys and stream names; `""`: the host name'),
    )
    queue: int = field(
        default=DEFAULT_QUEUE,
        metadata=_doc("events queued per tap before new ones are dropped and counted", "events"),
    )

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lsl_latency_ms) and 0.0 <= self.lsl_latency_ms <= 10_000.0):
            raise ValueError(f"lsl_latency_ms must be in [0, 10000], got {self.lsl_latency_ms}")
        for key in ("zenoh_connect", "zenoh_listen"):
            for ep in getattr(self, key):
                try:
                    check_endpoint(ep)
                except ValueError as exc:
                    raise ValueError(f"{key}: {exc}") from None
        if self.zenoh_mode not in ("peer", "client"):
            raise ValueError(f"zenoh_mode must be peer or client, got {self.zenoh_mode!r}")
        if self.zenoh_mode == "client" and not self.zenoh_connect:
            raise ValueError("zenoh_mode = client needs a router in zenoh_connect")
        for key in ("zenoh_prefix", "name", "lsl_source_id"):
            value = getattr(self, key)
            if (value or key == "zenoh_prefix") and not _CHUNK_RE.match(value):
                raise ValueError(f"{key} must be letters, digits, '_', '-' or '.', got {value!r}")
        if not 1 <= self.queue <= MAX_QUEUE:
            raise ValueError(f"queue must be in 1..{MAX_QUEUE}, got {self.queue}")

    @property
    def zenoh(self) -> bool:
        """The zenoh bridge is on once it has an endpoint or may scout for peers."""
        return bool(self.zenoh_connect or self.zenoh_listen or self.zenoh_scouting)

    @property
    def any(self) -> bool:
        return bool(self.mcap_path) or self.lsl or self.zenoh


def add_tap_arguments(p: argparse.ArgumentParser) -> None:
    """``--mcap FILE``, ``--lsl``, ``--zenoh ENDPOINT`` (override ``[taps]``)."""
    g = p.add_argument_group("taps (docs/ecosystem.md)")
    g.add_argument("--mcap", metavar="FILE", help="also write an MCAP session log (Foxglove)")
    g.add_argument("--lsl", action="store_true", help="also publish Lab Streaming Layer outlets")
    g.add_argument(
        "--zenoh",
        metavar="ENDPOINT",
        action="append",
        default=[],
        help="also publish on zenoh, connecting to ENDPOINT (tcp/HOST:PORT; repeatable)",
    )
    g.add_argument(
        "--zenoh-listen",
        metavar="ENDPOINT",
        action="append",
        default=[],
        help="zenoh: listen on ENDPOINT for peers (tcp/0.0.0.0:7447)",
    )


def apply_tap_arguments(cfg: TapsConfig, args: argparse.Namespace) -> TapsConfig:
    """``cfg`` with the command line's tap flags applied (bad values: ValueError)."""
    changes: dict[str, object] = {}
    if getattr(args, "mcap", None):
        changes["mcap_path"] = str(args.mcap)
    if getattr(args, "lsl", False):
        changes["lsl"] = True
    connect = tuple(getattr(args, "zenoh", None) or ())
    listen = tuple(getattr(args, "zenoh_listen", None) or ())
    if connect:
        changes["zenoh_connect"] = (*cfg.zenoh_connect, *connect)
    if listen:
        changes["zenoh_listen"] = (*cfg.zenoh_listen, *listen)
    return dataclasses.replace(cfg, **changes) if changes else cfg  # type: ignore[arg-type]
