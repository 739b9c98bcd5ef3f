"""Clock offset and round-trip time from CONTROL ping/pong (NTP-style, sans-IO).

With t1 (ping sent, robot clock), t2 (received, human clock), t3 (pong sent,
human clock), t4 (pong received, robot clock):

    offset = ((t2 - t1) + (t3 - t4)) / 2      human clock - robot clock
    rtt    = (t4 - t1) - (t3 - t2)

The estimate kept is the one from the lowest-RTT exchange of a recent window:
queueing delay only ever adds, so the fastest exchange is the most symmetric.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

from hrc.wire import Pong


@dataclass(frozen=True, slots=True)
class ClockSample:
    offset_ns: int
    rtt_ns: int
    t_ns: int  # robot clock when measured


class ClockSync:
    def __init__(self, window: int = 16) -> None:
        self._samples: deque[ClockSample] = deque(maxlen=window)
        self._next_id = 1
        self._sent: dict[int, int] = {}
        self.counters = {"pings": 0, "pongs": 0, "unmatched_pongs": 0, "negative_rtt": 0}

    def ping(self, now_ns: int) -> tuple[int, int]:
        """(id, t1) for the next Ping; remembers it so its Pong can be matched."""
        pid = self._next_id
        self._next_id = (self._next_id + 1) & 0xFFFFFFFF or 1
        self._sent[pid] = now_ns
        if len(self._sent) > 64:  # pongs that never came
            self._sent.pop(next(iter(self._sent)))
        self.counters["pings"] += 1
        return pid, now_ns

    def pong(self, msg: Pong, t4_ns: int) -> ClockSample | None:
        t1 = self._sent.pop(msg.id, None)
        if t1 is None or t1 != msg.t1_ns:
            self.counters["unmatched_pongs"] += 1
            return None
        rtt = (t4_ns - t1) - (msg.t3_ns - msg.t2_ns)
        if rtt < 0:
            self.counters["negative_rtt"] += 1
            return None
        offset = ((msg.t2_ns - t1) + (msg.t3_ns - t4_ns)) // 2
        sample = ClockSample(offset, rtt, t4_ns)
        self._samples.append(sample)
        self.counters["pongs"] += 1
        return sample

    @property
    def best(self) -> ClockSample | None:
        return min(self._samples, key=lambda s: s.rtt_ns) if self._samples else None

    def to_robot_ns(self, human_ns: int) -> int | None:
        """A human-clock time on this host's clock, once an offset is known."""
        b = self.best
        return None if b is None else human_ns - b.offset_ns

    def reset(self) -> None:
        """A new human session (a restarted daemon): its clock may differ."""
        self._samples.clear()
        self._sent.clear()
