"""The answering side of ``status_request`` (SPEC.md 5.3), shared by both daemons.

Every request gets exactly one ``status`` datagram, so a request never draws
more than one reply (the amplification stays that of v1.0: SPEC.md 5.3,
docs/security.md). A new request (``answer`` 0) takes a snapshot of the
daemon's counters, ranks them (``hrc.wire.status_rank``), splits them
(``hrc.wire.status_parts``) and answers with part 1; a split answer is kept for
``ttl_s`` so that the client can ask for its other parts (``answer``, ``part``)
and get the same snapshot. An answer that is no longer kept (or a part it does
not have) is answered with part 1 of a new answer: the new id tells the client
to start over. Sans-IO: the caller passes the time.
"""

from __future__ import annotations

import secrets
from collections import Counter, OrderedDict
from collections.abc import Callable
from typing import Final

from hrc.wire.control import Status, StatusRequest
from hrc.wire.status_parts import split_status
from hrc.wire.status_rank import rank_counters

#: How long a split answer is kept for its other parts, and how many are kept.
ANSWER_TTL_S: Final[float] = 10.0
ANSWERS_KEPT: Final[int] = 4


class StatusAnswers:
    """Builds, ranks, splits and keeps the answers of one status server."""

    def __init__(
        self, *, ttl_s: float = ANSWER_TTL_S, keep: int = ANSWERS_KEPT, first_id: int | None = None
    ) -> None:
        self.ttl_s = ttl_s
        self.keep = keep
        # A random first id: a restarted daemon does not reuse the ids of the last run.
        self._next = first_id if first_id is not None else secrets.randbits(31) | 1
        self._kept: OrderedDict[int, tuple[float, list[Status]]] = OrderedDict()
        #: ``new`` answers built, ``split`` of them in more than one part,
        #: ``parts`` served from a kept answer, ``expired`` requests for one no longer kept.
        self.counters: Counter[str] = Counter()

    def _new_id(self) -> int:
        answer = self._next
        self._next = self._next % 0xFFFFFFFF + 1  # u32, never 0
        return answer

    def reply(self, request: StatusRequest, now_s: float, snapshot: Callable[[], Status]) -> Status:
        """The one ``Status`` to send for ``request``; ``snapshot`` is called only
        for a new answer (it may raise ``ValueError``: nothing to answer with)."""
        for answer, (t, _) in list(self._kept.items()):
            if now_s - t > self.ttl_s:
                del self._kept[answer]
        if request.answer:
            kept = self._kept.get(request.answer)
            if kept is not None and request.part <= len(kept[1]):
                self.counters["parts"] += 1
                return kept[1][request.part - 1]
            self.counters["expired"] += 1
        st = snapshot()
        answer = self._new_id()
        parts = split_status(st.uptime_s, rank_counters(st.counters), answer=answer)
        self.counters["new"] += 1
        if len(parts) > 1:
            self.counters["split"] += 1
            self._kept[answer] = (now_s, parts)
            while len(self._kept) > self.keep:
                self._kept.popitem(last=False)
        return parts[0]


__all__ = ["ANSWERS_KEPT", "ANSWER_TTL_S", "StatusAnswers"]
