"""Validate incoming datagrams on the robot side (sans-IO).

Every datagram is decoded and checked before anything acts on it: unknown
senders, undecodable bytes (bad trailer, wrong version, ...), duplicates,
reordered and late FRAMEs are dropped and counted by reason; with a MAC
trailer, replays of verified datagrams too (``drop_replay``), so nothing that
failed a check reaches the intent model. A new session id
(the human daemon restarted) resets the per-session state and says so, so the
intent model can reset its state too. No accepted FRAME for ``stale_ns`` means
stale input: the caller must not start a new response until fresh data comes.
"""

from __future__ import annotations

import ipaddress
from collections import Counter
from dataclasses import dataclass

from hrc.errors import DecodeError
from hrc.security.replay import ReplayGuard
from hrc.wire import ControlDatagram, FrameDatagram, decode_datagram
from hrc.wire.trailer import CRC32, Trailer

_U32 = 1 << 32


@dataclass(frozen=True, slots=True)
class AcceptedFrame:
    frame: FrameDatagram
    recv_ns: int
    #: The first frame of a new human session: reset per-session state.
    new_session: bool
    #: Frames the sequence skipped since the previous accepted one (lost on the way).
    lost_before: int


def _seq_ahead(new: int, old: int) -> int:
    """How far ``new`` is ahead of ``old`` on the u32 sequence circle (negative: behind)."""
    d = (new - old) % _U32
    return d if d < _U32 // 2 else d - _U32


class FrameReceiver:
    def __init__(
        self,
        human: tuple[str, int],
        *,
        stale_ns: int = 100_000_000,
        max_age_ns: int | None = None,
        trailer: Trailer = CRC32,
        replay: ReplayGuard | None = None,
    ) -> None:
        self.human = (str(ipaddress.ip_address(human[0])), human[1])
        self.stale_ns = stale_ns
        # A FRAME whose send time is older than this (after clock sync) is late.
        self.max_age_ns = max_age_ns
        self.trailer = trailer
        # With a MAC: a verified datagram seen before (a replay) is dropped too.
        self.replay = replay
        self.session_id: int | None = None
        self.last_seq: int | None = None
        self.last_accept_ns: int | None = None
        self._announced = False  # the current session's first frame was delivered
        self.counters: Counter[str] = Counter()

    def _from_human(self, addr: tuple[str, int]) -> bool:
        try:
            return (str(ipaddress.ip_address(addr[0])), addr[1]) == self.human
        except ValueError:
            return False

    def receive(
        self, data: bytes, addr: tuple[str, int], recv_ns: int, *, sent_robot_ns: int | None = None
    ) -> AcceptedFrame | ControlDatagram | None:
        """A validated FRAME or CONTROL from the human daemon, or None (dropped, counted).

        ``sent_robot_ns``: the FRAME's send time on this host's clock, if known
        (``ClockSync``), to drop late frames.
        """
        c = self.counters
        c["datagrams"] += 1
        if not self._from_human(addr):
            c["drop_unknown_sender"] += 1
            return None
        try:
            d = decode_datagram(data, self.trailer)
        except DecodeError as exc:
            c[f"drop_{exc.reason}"] += 1
            return None
        if self.replay is not None and self.replay.check(
            self.human[0], d.session_id, data[3], d.seq
        ):
            c["drop_replay"] += 1
            return None
        if isinstance(d, ControlDatagram):
            c["control"] += 1
            return d
        lost = 0
        if d.session_id != self.session_id:
            if self.session_id is not None:
                c["sessions_changed"] += 1
            self.session_id = d.session_id
            self._announced = False
        else:
            assert self.last_seq is not None
            ahead = _seq_ahead(d.seq, self.last_seq)
            if ahead == 0:
                c["drop_duplicate"] += 1
                return None
            if ahead < 0:
                c["drop_reordered"] += 1
                return None
            lost = ahead - 1
            c["lost"] += lost
        if (
            self.max_age_ns is not None
            and sent_robot_ns is not None
            and recv_ns - sent_robot_ns > self.max_age_ns
        ):
            c["drop_late"] += 1
            # Still advances the sequence: an older one arriving after it is reordered.
            self.last_seq = d.seq
            return None
        self.last_seq = d.seq
        self.last_accept_ns = recv_ns
        c["frames"] += 1
        new_session = not self._announced
        self._announced = True
        return AcceptedFrame(d, recv_ns, new_session, lost)

    def stale(self, now_ns: int) -> bool:
        """No accepted FRAME for ``stale_ns``: no new trigger until fresh data."""
        return self.last_accept_ns is None or now_ns - self.last_accept_ns > self.stale_ns
