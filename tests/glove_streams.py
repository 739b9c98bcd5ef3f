"""Builders of glove byte streams with explicit timing, for framer tests.

Unlike ``hrc.glove.link_model`` (random faults from rates), these give a test
exact control: which byte is lost, where reads split, when the host stalls.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

from hrc.glove.message import BURST_SIZE, BYTE_TIME_S, NOMINAL_PERIOD_S, encode_burst

Reads = list[tuple[float, bytes]]


@dataclass
class BurstPlan:
    """What happens to one message's burst on the way to the host."""

    pressures: tuple[int, ...]
    # Fields are lists so that a plan equals a fresh ``BurstPlan(p)`` when clean.
    #: Indices (0..11) of bytes lost from this burst.
    lost: Sequence[int] = ()
    #: (index, xor mask) bit flips.
    flips: Sequence[tuple[int, int]] = ()
    #: Offsets (1..11) where the host's reads split the burst.
    splits: Sequence[int] = ()
    #: Garbage bytes arriving in the silence after the burst.
    garbage_after: bytes = b""
    #: The host stops reading after this burst for this long (s); bytes pile up.
    stall_after_s: float = 0.0
    intact: bool = field(init=False)

    def __post_init__(self) -> None:
        self.lost, self.flips, self.splits = list(self.lost), list(self.flips), list(self.splits)
        self.intact = not self.lost and not self.flips


def build_reads(
    plans: Sequence[BurstPlan],
    *,
    t0: float = 100.0,
    period_s: float = NOMINAL_PERIOD_S,
    latency_s: float = 0.0002,
) -> tuple[Reads, list[float]]:
    """Reads as the host would see them, and each burst's send time."""
    arrivals: list[tuple[float, int, bool]] = []  # (time, byte, read boundary before)
    sent: list[float] = []
    stalls: list[tuple[float, float]] = []
    t = t0
    for plan in plans:
        sent.append(t)
        raw = bytearray(encode_burst(tuple(plan.pressures)))
        for idx, mask in plan.flips:
            raw[idx] ^= mask
        keep = [k for k in range(BURST_SIZE) if k not in set(plan.lost)]
        split_set = set(plan.splits)
        first = True
        for k in keep:
            arrivals.append((t + (k + 1) * BYTE_TIME_S, raw[k], first or k in split_set))
            first = False
        for n, g in enumerate(plan.garbage_after):
            arrivals.append((t + 0.006 + n * BYTE_TIME_S, g, n == 0))
        if plan.stall_after_s:
            stalls.append((t + 0.002, t + 0.002 + plan.stall_after_s))
        t += period_s
    # Natural reads: one per burst piece (and per garbage run), shortly after it arrives.
    natural: list[tuple[float, bytearray]] = []
    for ta, b, boundary in arrivals:
        if boundary or not natural:
            natural.append((ta + latency_s, bytearray()))
        natural[-1] = (ta + latency_s, natural[-1][1])
        natural[-1][1].append(b)
    # A stall holds back every read that would have returned during it.
    reads: Reads = []
    for t_read, data in natural:
        end = next((s1 for s0, s1 in stalls if s0 <= t_read < s1), None)
        if end is not None and reads and reads[-1][0] == end:
            reads[-1] = (end, reads[-1][1] + bytes(data))
        else:
            reads.append((end if end is not None else t_read, bytes(data)))
    return reads, sent
