"""Sans-IO framer for the glove's doubled 6-byte messages.

Feed it ``(bytes, arrival_time | None)`` as reads return; it yields
``GloveFrame``s. A frame is emitted only when both copies of a message agree
*and* the framer has evidence that the 12 bytes are one burst in the right
phase (docs/glove-framing.md has the reasoning and the measurements):

* **silence**: a read that follows >= ``silence_s`` without bytes, and is no
  bigger than a burst, starts a burst. No burst spans a silence or a host
  stall, or takes longer than ``burst_span_s`` to arrive.
* **lock**: after a verified burst the next one is expected exactly 12 bytes
  later (or a whole number of bursts later, after corrupt ones).
* **run**: the next silence comes a whole number of bursts after an anchored
  start and the bursts in between verify: no byte was lost or added.
* **chain**: a verified burst followed by another verified burst, with no
  overlapping verified window that decodes to different values.

Silence + lock emits at once; the other combinations wait for the lookahead
that makes every overlapping rival visible. With timing, a window that a rival
phase could explain is refused, never guessed: zero false frames is the
requirement, recall comes second. Without timing (raw dumps) the phase whose run
of bursts outlasts its rivals wins, and ties are refused.
"""

from __future__ import annotations

import bisect
import dataclasses
import enum
from array import array
from dataclasses import dataclass
from typing import Final

from hrc.glove.message import BURST_SIZE, HEADER, MESSAGE_SIZE, NOMINAL_PERIOD_S, GloveFrame

_FF: Final = bytes((HEADER,))
# Per-byte marks on the first byte of a read that came after a time gap.
_STALL: Final = 1
_SILENCE: Final = 2


class _Verdict(enum.Enum):
    EMIT = enum.auto()
    WAIT = enum.auto()
    REJECT = enum.auto()


@dataclass(slots=True)
class FramerCounters:
    frames: int = 0
    bytes_in: int = 0
    bytes_discarded: int = 0
    #: Times phase was (re)acquired after being lost or moved.
    resyncs: int = 0
    #: Windows at an anchored position whose two copies disagreed.
    rejected_pairs: int = 0
    #: Verified windows refused because another phase was equally plausible.
    ambiguous: int = 0
    #: Message periods inferred lost (from the lock) before emitted frames.
    missed: int = 0

    def as_dict(self) -> dict[str, int]:
        return dataclasses.asdict(self)


class GloveFramer:
    """Turns the glove's byte stream into verified frames (see module docstring)."""

    def __init__(
        self,
        *,
        silence_s: float = 0.004,
        burst_span_s: float = 0.003,
        period_s: float = NOMINAL_PERIOD_S,
        max_projected_misses: int = 8,
        hold_bursts: int = 64,
    ) -> None:
        if not 0 < silence_s < period_s:
            raise ValueError("silence_s must be positive and shorter than the period")
        self.silence_s = silence_s
        self.burst_span_s = burst_span_s
        self.period_s = period_s
        self.max_projected_misses = max_projected_misses
        # How far to look for the silence that ends a run of whole bursts.
        self._run_horizon = (max_projected_misses + 1) * BURST_SIZE + 1
        # How long to hold a window while rival phases both go on (~0.75 s).
        self._hold_bytes = hold_bursts * BURST_SIZE
        self.counters = FramerCounters()
        self.reset()

    def reset(self) -> None:
        """Forget the stream (e.g. after reopening the device); counters stay."""
        self._buf = bytearray()
        self._bnd = bytearray()  # _SILENCE/_STALL on the first byte of a read after a gap
        self._bt = array("d")  # per byte: when its read returned (timed input)
        self._base = 0  # absolute index of _buf[0]
        self._pos = 0  # absolute index of the next candidate start
        self._emitted_end = 0  # absolute end of the last emitted frame
        self._read_ends: list[int] = []  # absolute end index of each buffered read
        self._read_times: list[float | None] = []
        self._last_t: float | None = None
        self._tick_t: float | None = None
        self._last_read = (0, 0)  # absolute (start, end) of the newest read
        self._frame_at_read_start = False  # a frame began at that read's first byte
        self._timed = False
        self._lock: int | None = None
        self._last_frame_t: float | None = None
        self._resync_pending = True

    @property
    def locked(self) -> bool:
        return self._lock is not None

    def feed(self, data: bytes, t: float | None = None) -> list[GloveFrame]:
        """Add one read's bytes (``t``: when the read returned); return new frames."""
        self.counters.bytes_in += len(data)
        if data:
            boundary = 0
            if t is not None:
                self._timed = True
                # The first read is taken as following silence: a stream is opened
                # before the glove starts, or a capture starts; a wrong guess costs
                # nothing, since silence alone never emits without more evidence.
                if self._last_t is None or t - self._last_t >= self.silence_s:
                    # A small read after silence starts a burst; a big one is a host
                    # stall whose first byte may be anywhere. No burst spans either.
                    boundary = _SILENCE if len(data) <= BURST_SIZE else _STALL
                self._last_t = t
            self._buf += data
            # Untimed reads (never mixed in practice) keep the arrays aligned.
            t_read = t if t is not None else (self._last_t or 0.0)
            self._bt.extend(array("d", (t_read,)) * len(data))
            self._bnd.append(boundary)
            self._bnd += bytes(len(data) - 1)
            self._read_ends.append(self._base + len(self._buf))
            self._last_read = (self._read_ends[-1] - len(data), self._read_ends[-1])
            self._frame_at_read_start = False
            self._read_times.append(t)
        return self._scan(final=False)

    def tick(self, now: float) -> list[GloveFrame]:
        """No byte arrived between the last read and ``now`` (same clock as ``t``).

        A transport calls this ``silence_s`` after a read when ``pending``: the
        silence then ends the bytes at hand as a burst would, so frames held for
        the next read's evidence leave now instead of a period later.
        """
        if self._last_t is not None and now > self._last_t:
            self._tick_t = now
        return self._scan(final=False)

    @property
    def pending(self) -> bool:
        """Bytes wait for more evidence (a ``tick`` after silence may release them)."""
        return len(self._buf) - (self._pos - self._base) >= BURST_SIZE

    def _in_last_read_from_frame_end(self, a: int, n: int) -> bool:
        """``a`` (the last frame's end) lies in the newest read, a whole number of
        bursts after its start, and that read ends the data (``n``, relative)."""
        r0, r1 = self._last_read
        return r1 == self._base + n and r0 <= a and (a - r0) % BURST_SIZE == 0 and (
            r0 == a or self._frame_at_read_start
        )

    def _quiet_after_last_read(self) -> bool:
        return (
            self._tick_t is not None
            and self._last_t is not None
            and self._tick_t - self._last_t >= self.silence_s
        )

    def flush(self) -> list[GloveFrame]:
        """End of input: decide what can be decided with the bytes at hand."""
        return self._scan(final=True)

    # -- internals -----------------------------------------------------------

    def _valid(self, i: int) -> bool:
        """Both copies agree and no silence falls inside the window (relative ``i``)."""
        b = self._buf
        if b[i] != HEADER or b[i + MESSAGE_SIZE] != HEADER:
            return False
        if b[i + 1 : i + MESSAGE_SIZE] != b[i + MESSAGE_SIZE + 1 : i + BURST_SIZE]:
            return False
        if not self._timed:
            return True
        # A burst never spans a silence or a stall, and takes ~1 ms on the wire.
        if any(self._bnd[i + 1 : i + BURST_SIZE]):
            return False
        bt = self._bt
        return bt[i + BURST_SIZE - 1] - bt[i] <= self.burst_span_s

    def _bytes_valid(self, j: int) -> bool:
        b = self._buf
        return (
            b[j] == HEADER
            and b[j + MESSAGE_SIZE] == HEADER
            and b[j + 1 : j + MESSAGE_SIZE] == b[j + MESSAGE_SIZE + 1 : j + BURST_SIZE]
        )

    def _competitors(self, i: int, lo: int) -> list[int]:
        """Verified windows overlapping ``i`` that decode to other values."""
        payload = self._buf[i + 1 : i + MESSAGE_SIZE]
        hi = min(i + BURST_SIZE, len(self._buf) - BURST_SIZE + 1)
        return [
            j
            for j in range(max(lo, i - BURST_SIZE + 1), hi)
            if j != i and self._valid(j) and self._buf[j + 1 : j + MESSAGE_SIZE] != payload
        ]

    def _chain(self, j: int) -> tuple[int, bool]:
        """How many bursts verify in phase with ``j`` (one corrupt burst is bridged,
        two in a row end the run), and whether the data ran out first."""
        n = len(self._buf)
        count = 1
        k = j + BURST_SIZE
        misses = 0
        while k + BURST_SIZE <= n:
            if self._valid(k):
                count += 1
                misses = 0
            else:
                misses += 1
                if misses > 1:
                    return count, False
            k += BURST_SIZE
        return count, True

    def _resolve(self, i: int, lo: int, final: bool, *, need_chain: bool) -> _Verdict:
        """Pick the phase whose run of bursts outlasts every rival's.

        A wrong phase made valid by 255 payload dies when the payload changes;
        the true phase goes on. While rivals both go on, hold (up to a bound).
        """
        if len(self._buf) < i + 2 * BURST_SIZE and not final:
            return _Verdict.WAIT  # rivals overlapping this window are not all visible yet
        rivals = self._competitors(i, lo)
        forced = final or len(self._buf) - i >= self._hold_bytes
        mine, alive = self._chain(i)
        # Half a burst off, a static hand verifies too (second copy + next first
        # copy) with the same values; only a change of values ends that phase.
        for j in (i - MESSAGE_SIZE, i + MESSAGE_SIZE):
            if j >= lo and j + BURST_SIZE <= len(self._buf) and self._valid(j):
                theirs, their_alive = self._chain(j)
                if theirs > mine and not alive:
                    return _Verdict.REJECT
                if theirs >= mine and (alive or their_alive) and not forced:
                    return _Verdict.WAIT
        if not rivals and not need_chain:
            return _Verdict.EMIT
        if not rivals:
            if mine >= 2:
                return _Verdict.EMIT
            return _Verdict.WAIT if alive and not forced else _Verdict.REJECT
        best = 0
        rival_alive = False
        for j in rivals:
            count, a = self._chain(j)
            best = max(best, count)
            rival_alive = rival_alive or a
        if rival_alive and not alive and not forced:
            return _Verdict.REJECT if mine <= best else _Verdict.WAIT
        if mine > best and (not rival_alive or forced):
            return _Verdict.EMIT
        if (alive or rival_alive) and not forced:
            return _Verdict.WAIT
        self.counters.ambiguous += 1
        return _Verdict.REJECT

    def _decide(self, i: int, final: bool) -> _Verdict:
        n = len(self._buf)
        a = self._base + i
        lock = self._lock
        anchored_lock = (
            lock is not None
            and a >= lock
            and (a - lock) % BURST_SIZE == 0
            and (a - lock) // BURST_SIZE <= self.max_projected_misses
        )
        silence_before = self._timed and self._bnd[i] == _SILENCE
        if silence_before and anchored_lock:
            return _Verdict.EMIT
        # Rivals may start in bytes already skipped, back to the last frame's end.
        lo = max(self._emitted_end, a - BURST_SIZE + 1) - self._base
        if self._timed and (silence_before or anchored_lock):
            # The next silence ends a run of whole bursts when no byte was lost
            # or added since this (anchored) start: if every burst of the run
            # verifies, the run is in phase.
            horizon = min(n, i + self._run_horizon)
            nxt = self._bnd.find(_SILENCE, i + 1, horizon)
            direct = silence_before or a == self._emitted_end
            if nxt < 0 and self._quiet_after_last_read():
                nxt = n  # a tick says no byte came for a silence: the data ends a burst
            if (
                nxt < 0
                and a == self._emitted_end
                and self._in_last_read_from_frame_end(a, n)
                and (n - i) % BURST_SIZE == 0
                and all(self._valid(k) for k in range(i, n, BURST_SIZE))
            ):
                # One read (a late host) holding whole bursts from where the last frame
                # ended: the same evidence as a burst read alone after silence.
                return _Verdict.EMIT
            if nxt >= 0:
                if (nxt - i) % BURST_SIZE == 0:
                    # The run tiles exactly into bursts. A corrupt one among them is
                    # a flip (a lost byte would have shifted the rest); two could be
                    # a lost byte and an added one, which a rival would betray.
                    bad = sum(not self._valid(k) for k in range(i, nxt, BURST_SIZE))
                    # Bytes skipped since the last frame may hide a lost byte that a
                    # later added one cancels out: then a rival must not exist.
                    if (bad == 0 and direct) or (bad <= 1 and not self._competitors(i, lo)):
                        return _Verdict.EMIT
                if not silence_before:
                    # Bytes were lost or added before the next silence and the lock
                    # alone cannot say where: this window may be the shifted one.
                    self.counters.ambiguous += 1
                    return _Verdict.REJECT
            elif horizon < i + self._run_horizon:
                if not final:
                    return _Verdict.WAIT
                if not silence_before:
                    return _Verdict.REJECT  # the input ended before the run could be checked
        anchored = silence_before or anchored_lock
        if self._timed:
            # Timing is available but did not settle the phase (a host stall
            # merged reads): refuse rather than guess between verified phases.
            if len(self._buf) < i + (2 if anchored else 3) * BURST_SIZE:
                if not final:
                    return _Verdict.WAIT
                if not anchored:
                    return _Verdict.REJECT  # a chain cut by the end of input proves little
            if not anchored and (
                len(self._buf) < i + 2 * BURST_SIZE or not self._valid(i + BURST_SIZE)
            ):
                return _Verdict.REJECT  # a lone window is no evidence of phase
            if self._competitors(i, lo) or (not anchored and self._competitors(i + BURST_SIZE, lo)):
                self.counters.ambiguous += 1
                return _Verdict.REJECT
            return _Verdict.EMIT
        return self._resolve(i, lo, final, need_chain=not anchored)

    def _time_of(self, abs_index: int) -> float | None:
        k = bisect.bisect_right(self._read_ends, abs_index)
        return self._read_times[k] if k < len(self._read_times) else None

    def _scan(self, final: bool) -> list[GloveFrame]:
        out: list[GloveFrame] = []
        buf = self._buf
        c = self.counters
        while True:
            i = self._pos - self._base
            if len(buf) - i < BURST_SIZE:
                break
            if buf[i] != HEADER:
                # Skip straight to the next header byte.
                nxt = buf.find(_FF, i + 1)
                step = (nxt if nxt >= 0 else len(buf)) - i
                self._advance(step)
                continue
            if not self._valid(i):
                if self._lock is not None and self._base + i == self._lock:
                    c.rejected_pairs += 1
                self._advance(1)
                continue
            verdict = self._decide(i, final)
            if verdict is _Verdict.WAIT:
                break
            if verdict is _Verdict.REJECT:
                self._advance(1)
                continue
            out.append(self._emit(i))
        self._compact()
        return out

    def _advance(self, step: int) -> None:
        self._pos += step
        self.counters.bytes_discarded += step
        lock = self._lock
        if lock is not None and self._pos > lock + self.max_projected_misses * BURST_SIZE:
            self._lock = None
            self._resync_pending = True

    def _emit(self, i: int) -> GloveFrame:
        a = self._base + i
        c = self.counters
        lock = self._lock
        missed = 0
        resync = False
        if lock is not None and a >= lock and (a - lock) % BURST_SIZE == 0:
            missed = (a - lock) // BURST_SIZE
        else:
            resync = True
            c.resyncs += 1
        t = self._time_of(a + BURST_SIZE - 1)
        if resync and t is not None and self._last_frame_t is not None:
            missed = max(0, round((t - self._last_frame_t) / self.period_s) - 1)
        if self._resync_pending:
            resync = True
            self._resync_pending = False
        p = self._buf[i + 1 : i + MESSAGE_SIZE]
        frame = GloveFrame((p[0], p[1], p[2], p[3], p[4]), t, missed, resync, a)
        if a == self._last_read[0]:
            self._frame_at_read_start = True
        self._pos = a + BURST_SIZE
        self._emitted_end = self._pos
        self._lock = self._pos
        if t is not None:
            self._last_frame_t = t
        c.frames += 1
        c.missed += missed
        return frame

    def _compact(self) -> None:
        # Keep the bytes a rival window starting before the scan position may need.
        keep_from = max(self._emitted_end, self._pos - BURST_SIZE + 1)
        drop = keep_from - self._base
        if drop <= 0:
            return
        del self._buf[:drop]
        del self._bnd[:drop]
        del self._bt[:drop]
        self._base = keep_from
        k = bisect.bisect_right(self._read_ends, self._base)
        if k:
            del self._read_ends[:k]
            del self._read_times[:k]
