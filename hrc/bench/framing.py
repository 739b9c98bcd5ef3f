"""``hrc-human bench framing``: our glove framer against the thesis' ``rfind(255)``.

Both decoders see the same fault-injected captures (the link model, or a capture
with a ``.truth.json`` beside it). Reported per decoder: throughput (MB/s of
input, CPU time), per-frame CPU cost, false frames, duplicates, recall, and the
latency from a message being sent to its frame being returned (p50/p99/max).
"""

from __future__ import annotations

import gc
import json
import random
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Protocol

from hrc.bench.stats import summary
from hrc.glove.framer import GloveFramer
from hrc.glove.link_model import LinkFaults, SentMessage, simulate_link
from hrc.glove.message import GloveFrame, Pressures
from hrc.glove.rfind_baseline import RfindBaseline
from hrc.glove.scoring import score_frames

Reads = Sequence[tuple[float, bytes]]


class _Decoder(Protocol):
    def feed(self, data: bytes, t: float | None = None) -> list[GloveFrame]: ...

    def flush(self) -> list[GloveFrame]: ...


@dataclass(frozen=True)
class Dataset:
    name: str
    reads: Reads
    messages: Sequence[SentMessage]


@dataclass
class Row:
    dataset: str
    decoder: str
    mb_per_s: float
    cpu_us_per_read: dict[str, float]
    frames: int
    false_frames: int
    #: Frames of bursts corrupted identically in both copies: no framer can tell.
    forged_frames: int
    duplicates: int
    recall: float
    latency_ms: dict[str, float]


def realistic_pressures(n: int, seed: int) -> list[Pressures]:
    """Fingers pressing and releasing, sometimes saturating at 255, with sensor noise."""
    rng = random.Random(seed)
    level = [rng.uniform(0, 40) for _ in range(5)]
    target = list(level)
    out: list[Pressures] = []
    for k in range(n):
        if k % 60 == 0:  # a new grasp phase every ~0.7 s
            grab = rng.random() < 0.5
            target = [rng.uniform(180, 320) if grab else rng.uniform(0, 40) for _ in range(5)]
        vals = []
        for f in range(5):
            level[f] += 0.15 * (target[f] - level[f])
            vals.append(min(255, max(0, round(level[f] + rng.gauss(0, 1.5)))))
        out.append((vals[0], vals[1], vals[2], vals[3], vals[4]))
    return out


def simulated_datasets(seconds: float, seed: int) -> list[Dataset]:
    n = int(seconds / 0.0115)
    out = []
    for name, faults in (
        ("clean", LinkFaults()),
        ("mild (1e-3 loss+flips)", LinkFaults.mild()),
        ("harsh (1% loss, stalls, garbage)", LinkFaults.harsh()),
    ):
        link = simulate_link(realistic_pressures(n, seed), faults=faults, seed=seed, start_offset=5)
        out.append(Dataset(name, link.reads, link.messages))
    return out


def capture_dataset(path: Path) -> Dataset:
    """A glove capture with ground truth in ``NAME.truth.json`` beside it."""
    from hrc.capture import open_capture  # noqa: PLC0415 - only this path needs it

    truth_path = path.with_suffix("").with_suffix(".truth.json")
    truth = json.loads(truth_path.read_text())["messages"]
    messages = [SentMessage(m["k"], m["t_sent"], tuple(m["pressure"]), m["intact"]) for m in truth]
    reads = [(rec.t, rec.data) for rec in open_capture(path)]
    return Dataset(path.name, reads, messages)


def run_decoder(name: str, make: Callable[[], _Decoder], ds: Dataset, timed: bool = True) -> Row:
    dec = make()
    frames: list[tuple[tuple[int, ...], float]] = []
    latencies: list[float] = []
    cpu: list[float] = []
    total = 0
    gc.disable()
    try:
        for t, data in ds.reads:
            t0 = time.perf_counter()
            out = dec.feed(data, t if timed else None)
            cpu.append(time.perf_counter() - t0)
            total += len(data)
            frames += [(fr.pressures, fr.time if fr.time is not None else t) for fr in out]
            # Latency counts from the burst's send to the read that returned the frame.
            latencies += [t] * len(out)
        frames += [(fr.pressures, ds.reads[-1][0]) for fr in dec.flush()]
    finally:
        gc.enable()
    s = score_frames(frames, ds.messages)
    sent = {m.pressures: [] for m in ds.messages}  # type: dict[tuple[int, ...], list[float]]
    for m in ds.messages:
        sent[m.pressures].append(m.t_sent)
    lat_ms: list[float] = []
    for (p, t_frame), t_ret in zip(frames, latencies, strict=False):
        ts = [x for x in sent.get(tuple(p), []) if x <= t_frame]
        if ts:
            lat_ms.append((t_ret - ts[-1]) * 1e3)
    busy = sum(cpu)
    return Row(
        dataset=ds.name,
        decoder=name,
        mb_per_s=total / busy / 1e6 if busy else float("inf"),
        cpu_us_per_read={k: v * 1e6 if k != "n" else v for k, v in summary(cpu).items()},
        frames=s.frames,
        false_frames=s.false_frames,
        forged_frames=s.forged_frames,
        duplicates=s.duplicates,
        recall=s.recall,
        latency_ms=summary(lat_ms),
    )


DECODERS: dict[str, Callable[[], _Decoder]] = {
    "hrc GloveFramer": GloveFramer,
    "thesis rfind(255)": RfindBaseline,
}


def run(seconds: float = 60.0, seed: int = 1, captures: Sequence[Path] = ()) -> list[Row]:
    datasets = simulated_datasets(seconds, seed) + [capture_dataset(p) for p in captures]
    return [run_decoder(n, mk, ds) for ds in datasets for n, mk in DECODERS.items()]


def format_table(rows: Sequence[Row]) -> str:
    head = (
        f"{'dataset':34} {'decoder':18} {'MB/s':>7} {'frames':>7} {'false':>6} {'forged':>6} "
        f"{'dup':>5} "
        f"{'recall':>7} {'lat p50':>8} {'p99':>7} {'max':>7}  (ms)"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        lat = r.latency_ms
        lines.append(
            f"{r.dataset[:34]:34} {r.decoder:18} {r.mb_per_s:7.2f} {r.frames:7d} "
            f"{r.false_frames:6d} {r.forged_frames:6d} {r.duplicates:5d} {r.recall:7.2%} "
            f"{lat['p50']:8.2f} {lat['p99']:7.2f} {lat['max']:7.2f}"
        )
    by = {(r.dataset, r.decoder): r for r in rows}
    for ds in dict.fromkeys(r.dataset for r in rows):
        ours, base = by.get((ds, "hrc GloveFramer")), by.get((ds, "thesis rfind(255)"))
        if ours and base and base.mb_per_s:
            lines.append(
                f"{ds[:34]:34} throughput ratio hrc/thesis = {ours.mb_per_s / base.mb_per_s:.2f}; "
                f"recall {ours.recall:.2%} vs {base.recall:.2%}; "
                f"false frames {ours.false_frames} vs {base.false_frames}"
            )
    return "\n".join(lines)


def to_json(rows: Sequence[Row], **meta: Any) -> str:
    return json.dumps(
        {"benchmark": "glove-framing", **meta, "rows": [asdict(r) for r in rows]}, indent=2
    )
