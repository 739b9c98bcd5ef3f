"""Event rate over a sliding one-second window."""

from __future__ import annotations

from collections import deque


class RateMeter:
    def __init__(self, window_ns: int = 1_000_000_000) -> None:
        self._t: deque[int] = deque()
        self._window = window_ns
        self.last_ns: int | None = None

    def tick(self, now_ns: int) -> None:
        self._t.append(now_ns)
        self.last_ns = now_ns
        self._trim(now_ns)

    def rate_hz(self, now_ns: int) -> float:
        self._trim(now_ns)
        return len(self._t) * 1e9 / self._window

    def age_s(self, now_ns: int) -> float | None:
        return None if self.last_ns is None else (now_ns - self.last_ns) / 1e9

    def _trim(self, now_ns: int) -> None:
        while self._t and self._t[0] < now_ns - self._window:
            self._t.popleft()
