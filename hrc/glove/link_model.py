"""A model of the glove -> Bluetooth SPP -> host-read path, with faults.

The firmware writes a 12-byte burst every ~11.5 ms; bytes cross the radio in
small packets, some are lost or corrupted, and the host's reads split and merge
bursts arbitrarily (a stalled host gets tens of ms of bytes at once). Tests, the
framing benchmark and the glove emulator all use this one model, so what the
framer is measured on is what it is tested on.
"""

from __future__ import annotations

import random
from collections.abc import Sequence
from dataclasses import dataclass, field

from hrc.glove.message import BURST_SIZE, BYTE_TIME_S, NOMINAL_PERIOD_S, Pressures, encode_burst


@dataclass(frozen=True, slots=True)
class LinkFaults:
    """Fault rates. Probabilities are per byte; rates per second."""

    byte_loss: float = 0.0
    bit_flip: float = 0.0
    #: Host stalls (no reads) per second and their duration range.
    stall_rate_hz: float = 0.0
    stall_s: tuple[float, float] = (0.02, 0.06)
    #: Bursts of random garbage bytes per second (a noisy link), and their length range.
    garbage_rate_hz: float = 0.0
    garbage_len: tuple[int, int] = (1, 8)

    @classmethod
    def mild(cls) -> LinkFaults:
        """Byte loss and bit flips at 1e-3: the recall >= 99% regime."""
        return cls(byte_loss=1e-3, bit_flip=1e-3)

    @classmethod
    def loaded_host(cls) -> LinkFaults:
        """Mild faults on a busy host: the reader runs 5-30 ms late 5 times a second,
        merging bursts into one read (what a loaded event loop does)."""
        return cls(byte_loss=1e-3, bit_flip=1e-3, stall_rate_hz=5.0, stall_s=(0.005, 0.03))

    @classmethod
    def harsh(cls) -> LinkFaults:
        """1% loss, 0.5% flips, stalls and garbage: the recall >= 95% regime."""
        return cls(byte_loss=1e-2, bit_flip=5e-3, stall_rate_hz=1.0, garbage_rate_hz=0.5)


@dataclass(frozen=True, slots=True)
class SentMessage:
    k: int
    t_sent: float
    pressures: Pressures
    #: False when a byte of either copy was lost or corrupted, or the capture began inside it.
    intact: bool
    #: When corruption hit both copies alike, the values the burst still verifies as:
    #: a forgery no framer can detect (docs/glove-framing.md).
    forged: Pressures | None = None


@dataclass(slots=True)
class SimulatedLink:
    """The result: reads as the host saw them, and the ground truth."""

    reads: list[tuple[float, bytes]] = field(default_factory=list)
    messages: list[SentMessage] = field(default_factory=list)

    @property
    def stream(self) -> bytes:
        return b"".join(b for _, b in self.reads)


def simulate_link(
    pressures: Sequence[Pressures],
    *,
    faults: LinkFaults | None = None,
    seed: int = 0,
    t0: float = 0.0,
    period_s: float = NOMINAL_PERIOD_S,
    period_jitter_s: float = 0.0004,
    read_latency_s: tuple[float, float] = (0.00005, 0.0008),
    start_offset: int = 0,
) -> SimulatedLink:
    """Simulate the glove sending ``pressures`` (one message each) to a reading host.

    ``start_offset`` drops that many bytes from the start, as when the host starts
    reading mid-stream.
    """
    faults = faults or LinkFaults()
    rng = random.Random(seed)
    # (arrival time, byte value, message index or -1 for garbage)
    wire: list[tuple[float, int, int]] = []
    damaged: set[int] = set()
    t = t0
    next_garbage = _next_event(rng, t, faults.garbage_rate_hz)
    sent_times: list[float] = []
    t_last = t0
    for k, p in enumerate(pressures):
        sent_times.append(t)
        burst = encode_burst(p)
        # SPP delivers bytes in small packets: each packet's bytes arrive together.
        j = 0
        while j < BURST_SIZE:
            n = rng.randint(1, BURST_SIZE - j)
            # Radio latency varies per packet, but SPP is a stream: never reorders.
            t_pkt = max(t + (j + n) * BYTE_TIME_S + rng.uniform(0.0, 0.0002), t_last)
            t_last = t_pkt
            for b in burst[j : j + n]:
                wire.append((t_pkt, b, k))
            j += n
        while next_garbage < t + period_s:
            if next_garbage > t + BURST_SIZE * BYTE_TIME_S:  # between bursts only
                t_last = max(t_last, next_garbage)
                for _ in range(rng.randint(*faults.garbage_len)):
                    wire.append((t_last, rng.randrange(256), -1))
            next_garbage = _next_event(rng, next_garbage, faults.garbage_rate_hz)
        t += period_s + rng.uniform(-period_jitter_s, period_jitter_s)
    wire.sort(key=lambda x: x[0])

    faulty: list[tuple[float, int]] = []
    received: dict[int, list[int]] = {}  # what arrived of each damaged message
    lost: set[int] = set()
    for i, (ta, b, k) in enumerate(wire):
        if i < start_offset or rng.random() < faults.byte_loss:
            if k >= 0:
                damaged.add(k)
                lost.add(k)
            continue
        if rng.random() < faults.bit_flip:
            b ^= 1 << rng.randrange(8)  # noqa: PLW2901 - the corrupted byte goes on
            if k >= 0:
                damaged.add(k)
        if k >= 0:
            received.setdefault(k, []).append(b)
        faulty.append((ta, b))

    reads = _host_reads(faulty, rng, faults, read_latency_s)
    messages = [
        SentMessage(
            k,
            sent_times[k],
            tuple(p),  # type: ignore[arg-type]
            k not in damaged,
            _forged(received.get(k, [])) if k in damaged and k not in lost else None,
        )
        for k, p in enumerate(pressures)
    ]
    return SimulatedLink(reads=reads, messages=messages)


def _forged(burst: list[int]) -> Pressures | None:
    """The values a corrupted burst still verifies as (both copies hit alike)."""
    if len(burst) == BURST_SIZE and burst[0] == burst[6] == 0xFF and burst[1:6] == burst[7:12]:
        return (burst[1], burst[2], burst[3], burst[4], burst[5])
    return None


def _next_event(rng: random.Random, t: float, rate_hz: float) -> float:
    return t + rng.expovariate(rate_hz) if rate_hz > 0 else float("inf")


def _host_reads(
    arrivals: list[tuple[float, int]],
    rng: random.Random,
    faults: LinkFaults,
    latency_s: tuple[float, float],
) -> list[tuple[float, bytes]]:
    """An event-driven reader: a read returns shortly after data arrives, with all
    bytes that arrived by then; during a stall nothing is read."""
    reads: list[tuple[float, bytes]] = []
    if not arrivals:
        return reads
    next_stall = _next_event(rng, arrivals[0][0], faults.stall_rate_hz)
    i = 0
    n = len(arrivals)
    last_read = -float("inf")
    while i < n:
        t_read = max(arrivals[i][0] + rng.uniform(*latency_s), last_read)
        if t_read >= next_stall:
            t_read = max(t_read, next_stall + rng.uniform(*faults.stall_s))
            next_stall = _next_event(rng, t_read, faults.stall_rate_hz)
        j = i
        while j < n and arrivals[j][0] <= t_read:
            j += 1
        reads.append((t_read, bytes(b for _, b in arrivals[i:j])))
        last_read = t_read
        i = j
    return reads
