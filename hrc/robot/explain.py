"""Explanations of the robot's behaviour: a record per decision and per action.

Edmonds et al. (2019) found that explaining a robot's behaviour raises people's
trust in it and how well they predict it, with two kinds of explanation: the
*symbolic* one (the parse so far, the chosen action and what comes next) and the
*haptic* one (forces shown on a green-to-red scale, normalised by the largest
force in the demonstrations). This module builds both, sans-IO:

* :class:`Explainer` watches every frame (O(1): a ring of the decoder's recent
  probabilities and the FRAME's pressures) and builds an
  :class:`ExplanationRecord` when the decoder decides (``decision``), when the
  response is handed to the arm (``action``) and when it ends (``done``);
* :meth:`ExplanationRecord.to_message` is the wire form (an ``explanation``
  CONTROL, protocol/SPEC.md 5.3): lists capped, numbers rounded, so that it fits
  one datagram; :class:`ExplanationSender` numbers and seals the datagrams;
* :class:`JsonLinesLog` appends each record as one JSON line.

docs/explanations.md describes the fields.
"""

from __future__ import annotations

import json
import math
import secrets
from collections import deque
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import IO, Any, Final

import numpy as np
import numpy.typing as npt

from hrc.errors import TransportError
from hrc.fingers import FINGERS
from hrc.robot.intent.decision import Decision
from hrc.robot.intent.gep_decoder import GepDecoder, allowed_after
from hrc.robot.intent.model_spec import DEFAULT_MAX_PRESSURE
from hrc.wire import CRC32, ControlDatagram, Trailer, encode_control
from hrc.wire.control import EXPLANATION_LIMITS, Explanation

#: Frames of the decoder's probabilities kept for a record's ``history``.
HISTORY_FRAMES: Final[int] = EXPLANATION_LIMITS["history"]
#: A class whose probability reached this in the history window was an alternative.
ALTERNATIVE_PROB: Final[float] = 0.5
EVENTS: Final[tuple[str, ...]] = ("decision", "action", "done")


def pressure_colour(level: float) -> str:
    """``#rrggbb`` on the seed's scale: 0 pure green, 1 pure red, linear between."""
    v = min(max(level, 0.0), 1.0) if math.isfinite(level) else 1.0
    return f"#{round(255 * v):02x}{round(255 * (1 - v)):02x}00"


def normalise_pressures(pressures: Sequence[int | float], max_pressure: float) -> tuple[float, ...]:
    """Each pressure / the demonstrations' largest, clamped to [0, 1], 3 decimals."""
    if not (math.isfinite(max_pressure) and max_pressure > 0):
        raise ValueError(f"max_pressure must be finite and > 0, got {max_pressure}")
    return tuple(round(min(max(float(p) / max_pressure, 0.0), 1.0), 3) for p in pressures)


def _clip(text: str, limit: int = EXPLANATION_LIMITS["str_bytes"]) -> str:
    """``text`` cut to ``limit`` UTF-8 bytes without splitting a character."""
    raw = text.encode("utf-8")
    if len(raw) <= limit:
        return text
    return raw[: limit - 3].decode("utf-8", "ignore") + "..."


@dataclass(frozen=True, slots=True)
class ExplanationRecord:
    """One explanation, as plain data (JSON lines, the CONTROL message, the CLI)."""

    event: str
    t_s: float
    n: int
    decoder: str = ""
    gesture: str = ""
    #: The decoder's probability of ``gesture`` now (grammar posterior for gep).
    prob: float = 0.0
    #: The same probability over the last frames, oldest first.
    history: tuple[float, ...] = ()
    #: The current parse (gep): the best prefix of the task grammar.
    parse: tuple[str, ...] = ()
    #: What the grammar predicts next: class -> probability (gep).
    next: dict[str, float] = field(default_factory=dict)
    action: str = ""
    reason: str = ""
    #: Alternatives the decoder did not take, each with why.
    rejected: tuple[str, ...] = ()
    #: Per finger (thumb .. pinky): pressure / the demonstrations' largest, in [0, 1].
    pressure: tuple[float, ...] = ()
    #: Per finger: ``#rrggbb`` from green (0) to red (1).
    colour: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.event not in EVENTS:
            raise ValueError(f"event must be one of {EVENTS}, got {self.event!r}")

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        for k, v in d.items():
            if isinstance(v, tuple):
                d[k] = list(v)
        return d

    def to_message(self) -> Explanation:
        """The wire form: capped lists, rounded numbers, clipped strings; always fits
        one datagram (the history, then the parse, are shortened until it does)."""
        lim = EXPLANATION_LIMITS
        nxt = sorted(self.next.items(), key=lambda kv: -kv[1])[: lim["next"]]
        msg = Explanation(
            event=self.event,
            t_s=round(self.t_s, 4),
            n=self.n,
            decoder=_clip(self.decoder, 16),
            gesture=_clip(self.gesture, 32),
            prob=round(self.prob, 3),
            history=tuple(round(v, 3) for v in self.history[-lim["history"] :]),
            parse=tuple(_clip(s, 32) for s in self.parse[-lim["parse"] :]),
            next={_clip(k, 32): round(v, 3) for k, v in nxt},
            action=_clip(self.action),
            reason=_clip(self.reason, 160),
            rejected=tuple(_clip(r) for r in self.rejected[: lim["rejected"]]),
            pressure=tuple(round(v, 3) for v in self.pressure[: lim["pressure"]]),
            colour=tuple(c[:7] for c in self.colour[: lim["colour"]]),
        )
        while not _fits(msg):
            if msg.history:
                msg = replace(msg, history=msg.history[len(msg.history) // 2 + 1 :])
            elif len(msg.parse) > 1:
                msg = replace(msg, parse=msg.parse[1:])
            else:
                msg = replace(msg, rejected=(), next={})
                break
        return msg

    @classmethod
    def from_message(cls, msg: Explanation) -> ExplanationRecord:
        if msg.event not in EVENTS:
            raise ValueError(f"unknown explanation event {msg.event!r}")
        return cls(**{k: getattr(msg, k) for k in cls.__dataclass_fields__})

    def line(self) -> str:
        """A one-line summary for a terminal (``hrc-robot explain``)."""
        parts = [f"{self.t_s:10.3f}", f"#{self.n}", f"{self.event:<8}"]
        if self.gesture:
            parts.append(
                f"{self.gesture} p={self.prob:.2f}" if self.event == "decision" else self.gesture
            )
        if self.parse:
            parts.append("parse [" + " ".join(self.parse) + "]")
        if self.next:
            k, v = max(self.next.items(), key=lambda kv: kv[1])
            parts.append(f"next {k} {v:.2f}")
        if self.action:
            parts.append(f"-> {self.action}")
        if self.reason:
            parts.append(f"({self.reason})")
        if self.rejected:
            parts.append("rejected: " + "; ".join(self.rejected))
        if self.pressure:
            parts.append(
                "pressure "
                + " ".join(f"{f[0]}{p:.2f}" for f, p in zip(FINGERS, self.pressure, strict=False))
            )
        return "  ".join(parts)


def _fits(msg: Explanation) -> bool:
    try:
        encode_control(ControlDatagram(1, 0, msg))
    except ValueError:  # the body is over CONTROL_MAX_BODY
        return False
    return True


class Explainer:
    """Builds explanation records from what the daemon sees; O(1) per frame."""

    def __init__(
        self,
        classes: Sequence[str],
        *,
        max_pressure: float = DEFAULT_MAX_PRESSURE,
        rest_class: str = "stand",
        decoder: str = "",
    ) -> None:
        normalise_pressures((), max_pressure)  # validates
        self.classes = tuple(classes)
        self.max_pressure = max_pressure
        self.rest = self.classes.index(rest_class)
        self.decoder = decoder
        self._probs: deque[npt.NDArray[np.float64]] = deque(maxlen=HISTORY_FRAMES)
        self._raw: deque[npt.NDArray[np.float64]] = deque(maxlen=HISTORY_FRAMES)
        self._pressures: tuple[int | float, ...] = ()
        self._n = 0

    def observe(
        self,
        probs: Sequence[float] | npt.NDArray[np.floating],
        pressures: Sequence[int | float],
        decoder: object = None,
    ) -> None:
        """One frame: the model's probabilities, the FRAME's pressures, and the
        decoder that just saw them (its grammar posterior is what it decides on)."""
        raw = np.asarray(probs, dtype=np.float64)
        post = decoder.posterior if isinstance(decoder, GepDecoder) else ()
        self._raw.append(raw)
        self._probs.append(np.asarray(post, dtype=np.float64) if len(post) else raw)
        self._pressures = tuple(pressures)

    def reset(self) -> None:
        self._probs.clear()
        self._raw.clear()

    def _next_n(self) -> int:
        self._n += 1
        return self._n

    def _haptic(self) -> tuple[tuple[float, ...], tuple[str, ...]]:
        levels = normalise_pressures(self._pressures, self.max_pressure)
        return levels, tuple(pressure_colour(v) for v in levels)

    def decision(self, decision: Decision, decoder: object = None) -> ExplanationRecord:
        """Why ``decision`` was taken: the parse, the probability over time, what
        comes next, and the alternatives that were not."""
        k = self.classes.index(decision.gesture)
        history = tuple(float(p[k]) for p in self._probs)
        parse: tuple[str, ...] = ()
        nxt: dict[str, float] = {}
        rejected = self._rejected(k, decoder)
        if isinstance(decoder, GepDecoder) and decoder.state is not None:
            parse = decoder.state.prefix
            nxt = decoder.state.next_symbol(decoder.grammar.classes)
        pressure, colour = self._haptic()
        return ExplanationRecord(
            event="decision",
            t_s=decision.t_s,
            n=self._next_n(),
            decoder=self.decoder,
            gesture=decision.gesture,
            prob=history[-1] if history else float(decision.probs[k]),
            history=history,
            parse=parse,
            next=nxt,
            reason=decision.reason,
            rejected=rejected,
            pressure=pressure,
            colour=colour,
        )

    def _rejected(self, chosen: int, decoder: object) -> tuple[str, ...]:
        """Other gestures the model saw in the window, and why they lost."""
        if not self._raw:
            return ()
        peak = np.max(np.stack(list(self._raw)), axis=0)
        gep = decoder if isinstance(decoder, GepDecoder) else None
        allowed: set[int] | None = None
        if gep is not None and gep.state is not None and gep.state.classes:
            allowed = allowed_after(gep.grammar, gep.state.classes[:-1])
        out = []
        for k, name in enumerate(self.classes):
            if k in (chosen, self.rest) or peak[k] < ALTERNATIVE_PROB:
                continue
            if (
                gep is not None
                and gep.state is not None
                and allowed is not None
                and k not in allowed
            ):
                before = " ".join(self.classes[c] for c in gep.state.classes[:-1])
                out.append(f"{name} (model {peak[k]:.2f}): ungrammatical after [{before}]")
            elif gep is not None:
                q = self._probs[-1][k] if self._probs else 0.0
                out.append(f"{name} (model {peak[k]:.2f}): grammar posterior {q:.2f}")
            else:
                out.append(f"{name} (model {peak[k]:.2f}): not held as long")
        return tuple(out)

    def action(self, t_s: float, gesture: str, action: str, reason: str) -> ExplanationRecord:
        """The response handed to the arm (or not: ``action`` says which)."""
        pressure, colour = self._haptic()
        return ExplanationRecord(
            event="action",
            t_s=t_s,
            n=self._next_n(),
            decoder=self.decoder,
            gesture=gesture,
            action=action,
            reason=reason,
            pressure=pressure,
            colour=colour,
        )

    def done(self, t_s: float, gesture: str, outcome: str) -> ExplanationRecord:
        """The response ended (``outcome``: completed, or the arm's error)."""
        pressure, colour = self._haptic()
        return ExplanationRecord(
            event="done",
            t_s=t_s,
            n=self._next_n(),
            decoder=self.decoder,
            gesture=gesture,
            action=outcome,
            pressure=pressure,
            colour=colour,
        )


@dataclass
class ExplanationSender:
    """Numbers and seals explanation CONTROL datagrams (the daemon sends them).

    ``trailer``: the daemon's (its MAC key when ``[security] key_file`` is set),
    so listeners holding the key can tell its explanations from forgeries.
    """

    session_id: int = field(default_factory=lambda: secrets.randbits(32) | 1)
    trailer: Trailer = CRC32
    _seq: int = 0

    def datagram(self, record: ExplanationRecord) -> bytes:
        self._seq = (self._seq + 1) & 0xFFFFFFFF
        dgram = ControlDatagram(self.session_id, self._seq, record.to_message())
        return encode_control(dgram, self.trailer)


class JsonLinesLog:
    """Appends one JSON object per record, flushed at once (a crash loses none)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        try:
            self._f: IO[str] = self.path.open("a", encoding="utf-8")
        except OSError as exc:
            raise TransportError(
                f"cannot open explanation log {self.path}: {exc.strerror or exc}"
            ) from exc
        self.errors = 0

    def write(self, record: ExplanationRecord) -> None:
        try:
            self._f.write(json.dumps(record.as_dict(), ensure_ascii=False, allow_nan=False) + "\n")
            self._f.flush()
        except (OSError, ValueError):
            self.errors += 1  # a full disk must not stop the robot: counted, not raised

    def close(self) -> None:
        self._f.close()


def record_from_dict(d: dict[str, Any]) -> ExplanationRecord:
    """A record from its ``as_dict`` form (a JSON-lines log entry)."""
    kw: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
    return ExplanationRecord(**kw)


def read_log(path: str | Path) -> list[ExplanationRecord]:
    """Every record of a JSON-lines log (tests, tools)."""
    lines = Path(path).read_text(encoding="utf-8").splitlines()
    return [record_from_dict(json.loads(line)) for line in lines if line.strip()]
