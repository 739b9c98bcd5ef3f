"""The replay window on (peer, session, sequence) (sans-IO, SPEC.md section 4.3).

A MAC proves who built a datagram, not that it is new: a captured datagram
replayed later still verifies. Each (peer host, session id, datagram kind)
keeps an IPsec-style sliding window (RFC 4303 section 3.4.3) of ``size``
sequence numbers below the highest seen: a number seen before, or older than
the window, is a replay. Sequence numbers wrap modulo 2^32; "ahead" means less
than half the circle ahead. The guard remembers the most recently used
``max_sessions`` streams, so replaying an earlier session of a peer is caught
too as long as that session is remembered.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Hashable
from typing import Final

_U32: Final = 1 << 32
_HALF: Final = 1 << 31
DEFAULT_WINDOW: Final[int] = 1024
DEFAULT_SESSIONS: Final[int] = 64


class ReplayWindow:
    """Accepts each sequence number of one stream at most once, within ``size`` of the top."""

    __slots__ = ("_bits", "_mask", "size", "top")

    def __init__(self, size: int = DEFAULT_WINDOW) -> None:
        if not 1 <= size < _HALF:
            raise ValueError(f"window size must be in 1..2^31-1, got {size}")
        self.size = size
        self._mask = (1 << size) - 1
        self.top: int | None = None  # highest sequence accepted
        self._bits = 0  # bit k set: top - k was accepted

    def check(self, seq: int) -> str | None:
        """None if ``seq`` is new (and remember it); else why not: ``"replay"``/``"too_old"``."""
        seq &= _U32 - 1
        if self.top is None:
            self.top, self._bits = seq, 1
            return None
        ahead = (seq - self.top) % _U32
        if 0 < ahead < _HALF:
            self._bits = ((self._bits << ahead) | 1) & self._mask if ahead < self.size else 1
            self.top = seq
            return None
        behind = (self.top - seq) % _U32
        if behind >= self.size:
            return "too_old"
        bit = 1 << behind
        if self._bits & bit:
            return "replay"
        self._bits |= bit
        return None


class ReplayGuard:
    """Replay windows for many streams, least recently used evicted beyond ``max_sessions``."""

    def __init__(self, size: int = DEFAULT_WINDOW, max_sessions: int = DEFAULT_SESSIONS) -> None:
        if max_sessions < 1:
            raise ValueError(f"max_sessions must be >= 1, got {max_sessions}")
        ReplayWindow(size)  # validates size
        self.size = size
        self.max_sessions = max_sessions
        self._windows: OrderedDict[Hashable, ReplayWindow] = OrderedDict()
        self.evicted = 0

    def check(self, peer: str, session_id: int, kind: int, seq: int) -> str | None:
        """None if the datagram is new; else the reason (``replay``, ``too_old``)."""
        key = (peer, session_id, kind)
        w = self._windows.get(key)
        if w is None:
            w = self._windows[key] = ReplayWindow(self.size)
            if len(self._windows) > self.max_sessions:
                self._windows.popitem(last=False)
                self.evicted += 1
        else:
            self._windows.move_to_end(key)
        return w.check(seq)

    def __len__(self) -> int:
        return len(self._windows)


__all__ = ["DEFAULT_SESSIONS", "DEFAULT_WINDOW", "ReplayGuard", "ReplayWindow"]
