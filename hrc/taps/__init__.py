"""Taps: the daemons' data, also published to the lab's tools (docs/ecosystem.md).

A daemon calls a :class:`TapSet` at the points where it already has the data:
``frame`` (each FRAME sent or accepted, its bytes unchanged), ``intent`` (the
model's probabilities), ``decision``, ``explanation``, ``command`` (a
trajectory the servo process ran, with its result) and ``servo_stats``. Each
call costs O(1) on the caller's thread: the event is put on a bounded queue
and a writer thread of each tap does the work (encoding, file I/O, network),
so no tap can block the asyncio loop or the servo process. A full queue drops
the event and counts it; a tap whose writer fails counts and logs the error and
the daemon goes on.

Implementations: :mod:`hrc.taps.mcap` (MCAP session log for Foxglove),
:mod:`hrc.taps.lsl` (Lab Streaming Layer outlets), :mod:`hrc.taps.zenoh`
(a zenoh bridge). :func:`open_taps` builds the ones ``[taps]`` asks for.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from hrc.errors import ConfigError
from hrc.taps.base import (
    KINDS,
    CommandEvent,
    DecisionEvent,
    Tap,
    TapContext,
    ThreadedTap,
    as_mapping,
    require,
    wall_offset_ns,
)
from hrc.taps.config import TapsConfig

__all__ = [
    "KINDS",
    "CommandEvent",
    "DecisionEvent",
    "Tap",
    "TapContext",
    "TapSet",
    "ThreadedTap",
    "as_mapping",
    "config_metadata",
    "open_taps",
    "require",
    "wall_offset_ns",
]


class TapSet:
    """The taps of one daemon; with none, each call is one truth test."""

    def __init__(self, taps: Sequence[Tap] = ()) -> None:
        self.taps: list[Tap] = list(taps)

    def __bool__(self) -> bool:
        return bool(self.taps)

    def frame(self, t_ns: int, data: bytes) -> None:
        for t in self.taps:
            t.frame(t_ns, data)

    def intent(self, t_ns: int, probs: Sequence[float] | npt.NDArray[np.floating]) -> None:
        if self.taps:
            # The model's output buffer is reused on the next step: copy it now.
            p = tuple(float(x) for x in probs)
            for t in self.taps:
                t.intent(t_ns, p)

    def decision(self, t_ns: int, event: DecisionEvent) -> None:
        for t in self.taps:
            t.decision(t_ns, event)

    def explanation(self, t_ns: int, record: Any) -> None:
        for t in self.taps:
            t.explanation(t_ns, record)

    def command(self, t_ns: int, event: CommandEvent) -> None:
        for t in self.taps:
            t.command(t_ns, event)

    def servo_stats(self, t_ns: int, stats: Mapping[str, Any]) -> None:
        for t in self.taps:
            t.servo_stats(t_ns, stats)

    def joints(self, t_ns: int, q: Sequence[float]) -> None:
        for t in self.taps:
            t.joints(t_ns, q)

    def counters(self) -> dict[str, int]:
        """``<tap>_<counter>`` for every tap (status output)."""
        out: dict[str, int] = {}
        for t in self.taps:
            name = getattr(t, "name", type(t).__name__)
            for k, v in getattr(t, "counters", {}).items():
                out[f"tap_{name}_{k}"] = v
        return out

    def close(self) -> None:
        """Close every tap (each writes what it has queued); the counters stay."""
        for t in self.taps:
            t.close()


def open_taps(cfg: TapsConfig, ctx: TapContext) -> TapSet:
    """The taps ``cfg`` asks for, opened and started. A tap that cannot open (its
    package missing, a bad endpoint, an unwritable file) is a ConfigError or a
    TransportError now, at start-up, never later; the ones already open are closed."""
    if cfg.name and not ctx.name:
        ctx = dataclasses.replace(ctx, name=cfg.name)
    taps: list[Tap] = []
    try:
        if cfg.mcap_path:
            from hrc.taps.mcap import McapTap  # noqa: PLC0415

            taps.append(McapTap(cfg.mcap_path, ctx, maxsize=cfg.queue))
        if cfg.lsl:
            from hrc.taps.lsl import LslTap  # noqa: PLC0415

            taps.append(LslTap(ctx, cfg, maxsize=cfg.queue))
        if cfg.zenoh:
            from hrc.taps.zenoh import ZenohTap  # noqa: PLC0415

            taps.append(ZenohTap(ctx, cfg, maxsize=cfg.queue))
    except ImportError as exc:
        for t in taps:
            t.close()
        why = f"a tap's package is not installed (see docs/ecosystem.md): {exc}"
        raise ConfigError(why) from exc
    except BaseException:
        for t in taps:
            t.close()
        raise
    return TapSet(taps)


def config_metadata(config: Any, **sections: Mapping[str, str]) -> dict[str, Mapping[str, str]]:
    """Session metadata for the taps: the effective configuration as JSON (one
    ``config`` section, key ``json``), plus ``sections``."""
    import json  # noqa: PLC0415

    from hrc.settings import to_mapping  # noqa: PLC0415

    try:
        text = json.dumps(to_mapping(config), default=str, sort_keys=True)
    except (TypeError, ValueError) as exc:
        text = json.dumps({"error": f"not serialisable: {exc}"})
    return {"config": {"json": text}, **sections}
