"""A ``status`` answer in numbered parts, and putting it back together (SPEC.md 5.3).

One CONTROL body holds 1024 bytes and 64 counters; a daemon with every tap and
the dashboard on has more. ``split_status`` cuts an answer (its counters already
in rank order, ``hrc.wire.status_rank``) into at most ``STATUS_MAX_PARTS``
parts, each a complete, valid ``Status`` within the body limits. An answer that
fits one datagram stays one datagram in the v1.0 form (no part fields). Part 1
of a split answer carries the highest-ranked counters plus
``counters_omitted`` (the counters of the answer not in part 1), so a client
that reads one datagram still gets a valid status that says what it lacks.

``merge_parts`` joins all the parts of one answer; ``StatusAssembler`` takes
parts as they arrive (any order, duplicated, from several answers) and says
which are still missing. Both are sans-IO.
"""

from __future__ import annotations

import math
from collections import Counter, OrderedDict, deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Final

import msgpack

from hrc.wire.constants import CONTROL_MAX_BODY
from hrc.wire.control import STATUS_MAX_PARTS, ControlDatagram, Scalar, Status, encode_control

#: The counter part 1 (and a one-part answer that had to leave counters out)
#: carries: how many counters of the answer are not in that datagram.
OMITTED: Final[str] = "counters_omitted"
#: SPEC.md 5.2: pairs per msgpack map; strings of at most 256 bytes.
MAX_PAIRS: Final[int] = 64
MAX_STR: Final[int] = 256
_I64_MIN: Final = -(1 << 63)
_U64_MAX: Final = (1 << 64) - 1


def _packed(obj: object) -> int:
    return len(msgpack.packb(obj, use_bin_type=True))


def encodable(key: str, value: Scalar) -> bool:
    """Can this counter go on the wire as it is (SPEC.md 5.2 limits, ``counters`` type)?"""
    if type(key) is not str or key == OMITTED or len(key.encode("utf-8", "replace")) > MAX_STR:
        return False
    if type(value) is bool:
        return True
    if type(value) is int:
        return _I64_MIN <= value <= _U64_MAX
    if type(value) is float:
        return math.isfinite(value)
    if type(value) is str:
        try:
            return len(value.encode("utf-8")) <= MAX_STR
        except UnicodeEncodeError:  # a lone surrogate
            return False
    return False


def _fits_one(uptime_s: float, counters: Mapping[str, Scalar]) -> bool:
    if len(counters) > MAX_PAIRS:
        return False
    body = {"type": Status.TYPE, "uptime_s": float(uptime_s), "counters": dict(counters)}
    return _packed(body) <= CONTROL_MAX_BODY


def split_status(
    uptime_s: float,
    counters: Mapping[str, Scalar],
    *,
    answer: int,
    max_parts: int = STATUS_MAX_PARTS,
) -> list[Status]:
    """``counters`` (in the order to keep) as the parts of answer ``answer``.

    Counters that cannot be encoded (a string over 256 bytes, an integer out of
    range, a non-finite float, the reserved name ``counters_omitted``) and, past
    ``max_parts`` parts, the lowest-ranked ones are left out and counted: part 1's
    ``counters_omitted`` and every part's ``total`` say so, never silently.
    """
    if not 1 <= max_parts <= STATUS_MAX_PARTS:
        raise ValueError(f"max_parts must be 1..{STATUS_MAX_PARTS}, got {max_parts}")
    if not 0 < answer <= 0xFFFFFFFF:
        raise ValueError(f"answer must be a non-zero u32, got {answer}")
    good = {k: v for k, v in counters.items() if encodable(k, v)}
    total = len(counters)
    if len(good) == total and _fits_one(uptime_s, good):
        return [Status(uptime_s=uptime_s, counters=good)]
    # The envelope at its largest: map16 header for the counters, every part field.
    envelope = (
        _packed(
            {
                "type": Status.TYPE,
                "uptime_s": float(uptime_s),
                "counters": {},
                "answer": answer,
                "part": max_parts,
                "parts": max_parts,
                "total": total,
            }
        )
        + 2
    )
    reserve = _packed(OMITTED) + _packed(total)  # part 1's counters_omitted
    chunks: list[dict[str, Scalar]] = [{}]
    room = CONTROL_MAX_BODY - envelope - reserve
    for k, v in good.items():
        size = _packed(k) + _packed(v)
        limit = MAX_PAIRS - (1 if len(chunks) == 1 else 0)
        if size > room or len(chunks[-1]) >= limit:
            if len(chunks) == max_parts:
                break  # the bound: the rest is counted, not sent
            chunks.append({})
            room = CONTROL_MAX_BODY - envelope
        chunks[-1][k] = v
        room -= size
    n = len(chunks)
    first = {**chunks[0], OMITTED: total - len(chunks[0])}
    if n == 1:  # nothing more fits one datagram: the v1.0 form, with what is left out
        return [Status(uptime_s=uptime_s, counters=first)]
    parts = [
        Status(
            uptime_s=uptime_s,
            counters=first if k == 1 else chunk,
            answer=answer,
            part=k,
            parts=n,
            total=total,
        )
        for k, chunk in enumerate(chunks, start=1)
    ]
    for p in parts:  # the arithmetic above is exact; the encoder has the last word
        encode_control(ControlDatagram(1, 0, p))
    return parts


def merge_parts(parts: Iterable[Status]) -> Status:
    """The whole answer from all its parts (any order); ``ValueError`` if one is
    missing or they disagree. Counters come in part order, which is rank order;
    ``counters_omitted`` is then what the daemon had but no part carried."""
    by_part = {p.part: p for p in parts}
    if not by_part:
        raise ValueError("no parts")
    first = by_part.get(1) or next(iter(by_part.values()))
    n, total, answer = first.parts, first.total, first.answer
    if n == 1:
        return Status(uptime_s=first.uptime_s, counters=dict(first.counters))
    if any((p.parts, p.total, p.answer) != (n, total, answer) for p in by_part.values()):
        raise ValueError(f"parts of answer {answer} disagree on parts/total")
    missing = [k for k in range(1, n + 1) if k not in by_part]
    if missing:
        raise ValueError(f"answer {answer}: part(s) {missing} of {n} missing")
    return _joined(by_part, n, total)


def _joined(by_part: Mapping[int, Status], n: int, total: int) -> Status:
    counters: dict[str, Scalar] = {}
    for k in range(1, n + 1):
        if k in by_part:
            counters.update((c, v) for c, v in by_part[k].counters.items() if c != OMITTED)
    if total > len(counters):
        counters[OMITTED] = total - len(counters)
    uptime = by_part[1].uptime_s if 1 in by_part else next(iter(by_part.values())).uptime_s
    return Status(uptime_s=uptime, counters=counters)


@dataclass
class _Answer:
    parts: int
    total: int
    got: dict[int, Status] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class Partial:
    """What arrived of an answer that is not complete: the parts in, the ones missing."""

    status: Status  # the parts in, joined; counters_omitted counts the rest
    parts: int
    missing: tuple[int, ...]
    answer: int


class StatusAssembler:
    """Parts from one peer as they arrive; ``add`` returns the whole answer once
    its last part is in. Answers are keyed by (session, answer id); the newest
    answer is the one ``missing`` and ``partial`` speak of. Duplicates, parts of
    an answer already complete (``late``) and parts that contradict their
    answer's part count are ignored, each counted (``counters``)."""

    def __init__(self, keep: int = 4) -> None:
        self.keep = keep
        self._answers: OrderedDict[tuple[int, int], _Answer] = OrderedDict()
        self._done: deque[tuple[int, int]] = deque(maxlen=keep)
        self.current: tuple[int, int] | None = None
        self.counters: Counter[str] = Counter()

    def add(self, session_id: int, status: Status) -> Status | None:
        if status.parts == 1:
            self.counters["whole"] += 1
            return merge_parts([status])
        key = (session_id, status.answer)
        if key in self._done:
            self.counters["late"] += 1
            return None
        entry = self._answers.get(key)
        if entry is None:
            entry = _Answer(status.parts, status.total)
            self._answers[key] = entry
            while len(self._answers) > self.keep:
                self._answers.popitem(last=False)
            self.current = key
        elif (entry.parts, entry.total) != (status.parts, status.total):
            self.counters["inconsistent"] += 1
            return None
        if status.part in entry.got:
            self.counters["duplicate"] += 1
            return None
        entry.got[status.part] = status
        self.counters["parts"] += 1
        if len(entry.got) == entry.parts:
            del self._answers[key]
            self._done.append(key)
            if self.current == key:
                self.current = None
            return _joined(entry.got, entry.parts, entry.total)
        return None

    def missing(self) -> tuple[int, ...]:
        """Part numbers the current answer still lacks (``()``: none pending)."""
        if self.current is None:
            return ()
        entry = self._answers[self.current]
        return tuple(k for k in range(1, entry.parts + 1) if k not in entry.got)

    def partial(self) -> Partial | None:
        """The current answer as far as it arrived, or None when nothing is pending."""
        if self.current is None:
            return None
        entry = self._answers[self.current]
        return Partial(
            status=_joined(entry.got, entry.parts, entry.total),
            parts=entry.parts,
            missing=self.missing(),
            answer=self.current[1],
        )


__all__ = [
    "MAX_PAIRS",
    "OMITTED",
    "Partial",
    "StatusAssembler",
    "encodable",
    "merge_parts",
    "split_status",
]
