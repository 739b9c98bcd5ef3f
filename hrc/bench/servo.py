"""``bench servo``: our absolute-deadline loop against the thesis loop, in one run.

Both replay the same 250 Hz trajectory on the sim arm (no latency) and are
measured from the arm's command timestamps: slip over the run (how much longer
than N ticks it took), period error, commands per deadline window and CPU.
``cyclictest`` (Debian rt-tests) gives the host's own timer latency when
installed. ``load=True`` keeps one core busy meanwhile.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import threading
import time
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from hrc.bench.stats import summary
from hrc.robot.arm.sim import SimArm
from hrc.robot.servo.clock import ABSOLUTE_SLEEP, MonotonicClock, realtime_setup
from hrc.robot.servo.limits import JointLimits
from hrc.robot.servo.loop import ServoLoop, thesis_loop
from hrc.robot.servo.stats import ServoStats

PERIOD_NS = 4_000_000
# A busy loop pinned to CPU 0 (where permitted).
_BUSY = (
    "import os\ntry:\n    os.sched_setaffinity(0, {0})\nexcept OSError:\n    pass\n"
    "while True:\n    pass\n"
)


@dataclass(frozen=True)
class LoopResult:
    """One loop's numbers; times in ms or us as named."""

    name: str
    commands: int
    wall_s: float
    rate_hz: float
    slip_ms: float  # (last - first command) - (n - 1) * period
    period_error_us: dict[str, float]
    lateness_us: dict[str, float] | None  # against the deadline grid; None without one
    max_per_window: int
    windows_without_command: int
    cpu_pct: float
    skipped_ticks: int | None = None  # ticks the loop paused for after stalls


def trajectory(seconds: float) -> npt.NDArray[np.float64]:
    """A slow joint-space wave that starts at rest and stays inside the limits."""
    n = max(2, round(seconds * 1e9 / PERIOD_NS))
    t = np.arange(n) * PERIOD_NS / 1e9
    traj = np.zeros((n, 7))
    traj[:, :6] = (0.2 * (1.0 - np.cos(2.0 * np.pi * 0.2 * t)))[:, None] - 0.1
    traj[:, 6] = 400.0
    return traj


def _windows(times: npt.NDArray[np.int64], t0: int) -> tuple[int, int]:
    w = (times - t0) // PERIOD_NS
    counts = np.bincount(w - w.min())
    return int(counts.max()), int(np.sum(counts == 0))


def _result(
    name: str,
    times: npt.NDArray[np.int64],
    grid_t0: int | None,
    *,
    wall: float,
    cpu: float,
    lateness: dict[str, float] | None,
) -> LoopResult:
    n = len(times)
    span = float(times[-1] - times[0])
    per_err = np.abs(np.diff(times) - PERIOD_NS) / 1e3
    max_w, empty = _windows(times, int(times[0]) if grid_t0 is None else grid_t0)
    s = summary(per_err.tolist())
    s["p99.9"] = float(np.percentile(per_err, 99.9))
    return LoopResult(
        name=name,
        commands=n,
        wall_s=wall,
        rate_hz=(n - 1) / (span / 1e9),
        slip_ms=(span - (n - 1) * PERIOD_NS) / 1e6,
        period_error_us=s,
        lateness_us=lateness,
        max_per_window=max_w,
        windows_without_command=empty,
        cpu_pct=100.0 * cpu / wall,
    )


def _ours(traj: npt.NDArray[np.float64]) -> LoopResult:
    arm = SimArm(q0=traj[0])
    stats = ServoStats()
    loop = ServoLoop(arm, JointLimits(), PERIOD_NS, stats)
    w0, c0 = time.monotonic(), time.process_time()
    res = loop.run_trajectory(traj, stop_event=threading.Event())
    wall, cpu = time.monotonic() - w0, time.process_time() - c0
    lat = stats.lateness.summary_us()
    out = _result(
        "absolute deadlines", arm.servo_times_ns(), res.t0_ns, wall=wall, cpu=cpu, lateness=lat
    )
    return replace(out, skipped_ticks=res.skipped_ticks)


class _RecordingClock(MonotonicClock):
    """Our loop's clock, keeping every wake-up lateness exactly (the stats'
    log histogram is ~9 % coarse; a ratio against cyclictest needs better)."""

    def __init__(self) -> None:
        super().__init__()
        self.lateness_ns: list[int] = []
        self._deadline: int | None = None

    def sleep_until(self, deadline_ns: int) -> None:
        super().sleep_until(deadline_ns)
        self._deadline = deadline_ns

    def now_ns(self) -> int:
        now = super().now_ns()
        if self._deadline is not None:
            self.lateness_ns.append(now - self._deadline)
            self._deadline = None
        return now


def _percentiles_us(values_ns: list[int] | npt.NDArray[np.int64]) -> dict[str, float]:
    a = np.asarray(values_ns, dtype=np.float64) / 1e3
    return {
        "p50": float(np.percentile(a, 50)),
        "p99": float(np.percentile(a, 99)),
        "p99.9": float(np.percentile(a, 99.9)),
        "max": float(a.max()),
        "over_1ms_pct": float(100.0 * np.mean(a > 1000.0)),
        "n": float(len(a)),
    }


def _cyclictest_samples(seconds: float) -> list[int] | str:
    """cyclictest's latencies (us) for one slice, from its 1 us histogram."""
    done = _run_cyclictest(seconds)
    if not isinstance(done, subprocess.CompletedProcess):
        return done
    out: list[int] = []
    for line in done.stdout.splitlines():
        m = re.match(r"^(\d+)\s+(\d+)\s*$", line)
        if m:
            out.extend([int(m.group(1))] * int(m.group(2)))
    over = re.search(r"# Histogram Overflows:\s*(\d+)", done.stdout)
    mx = re.search(r"# Max Latencies:\s*(\d+)", done.stdout)
    if over and mx:
        out.extend([int(mx.group(1))] * int(over.group(1)))  # bounded only by the max
    return out


def host_comparison(rounds: int = 10, slice_s: float = 1.0) -> dict[str, Any]:
    """Our loop and cyclictest at the same priority in alternating slices, so
    both see the same host; wake-up lateness of each, and our p99/p99.9 as a
    ratio of cyclictest's (the goal: within 1.2x)."""
    clock = _RecordingClock()
    cyc: list[int] = []
    traj = trajectory(slice_s)
    note = ""
    for _ in range(rounds):
        arm = SimArm(q0=traj[0])
        ServoLoop(arm, JointLimits(), PERIOD_NS, clock=clock).run_trajectory(
            traj, stop_event=threading.Event()
        )
        if note:
            continue  # no cyclictest: every round of ours still runs, so its figures stand
        got = _cyclictest_samples(slice_s)
        if isinstance(got, str):
            note = got
            continue
        cyc.extend(got)
    ours = _percentiles_us(clock.lateness_ns)
    out: dict[str, Any] = {"rounds": rounds, "slice_s": slice_s, "ours_us": ours}
    if note or not cyc:
        out["cyclictest"] = note or "no samples"
        return out
    host = _percentiles_us(np.asarray(cyc, dtype=np.int64) * 1000)
    out["cyclictest_us"] = host
    for q in ("p50", "p99", "p99.9"):
        out[f"ratio_{q}"] = ours[q] / host[q] if host[q] > 0 else float("inf")
    out["within_1_2x"] = out["ratio_p99"] <= 1.2 and out["ratio_p99.9"] <= 1.2
    return out


def _thesis(traj: npt.NDArray[np.float64]) -> LoopResult:
    arm = SimArm(q0=traj[0])
    w0, c0 = time.monotonic(), time.process_time()
    thesis_loop(arm, traj)
    wall, cpu = time.monotonic() - w0, time.process_time() - c0
    return _result(
        "thesis sleep(0.004 - elapsed)",
        arm.servo_times_ns(),
        None,
        wall=wall,
        cpu=cpu,
        lateness=None,
    )


def parse_cyclictest(text: str) -> dict[str, float]:
    """Summary of ``cyclictest -q -h N`` output: a 1 us histogram and max (us).

    Percentiles that fall among the histogram overflows are reported as the max.
    """
    counts: dict[int, int] = {}
    for line in text.splitlines():
        m = re.match(r"^(\d+)\s+(\d+)\s*$", line)
        if m:
            counts[int(m.group(1))] = int(m.group(2))
    out: dict[str, float] = {}
    mx = re.search(r"# Max Latencies:\s*(\d+)", text)
    mx_us = float(mx.group(1)) if mx else float("inf")
    over = re.search(r"# Histogram Overflows:\s*(\d+)", text)
    overflows = int(over.group(1)) if over else 0
    total = sum(counts.values()) + overflows
    if total:
        keys = sorted(counts)
        cum = np.cumsum([counts[k] for k in keys])
        for q in (50.0, 99.0, 99.9):
            idx = int(np.searchsorted(cum, q / 100.0 * total))
            # A percentile among the overflows is only bounded by the max.
            out[f"p{q:g}"] = float(keys[idx]) if idx < len(keys) else mx_us
        late = sum(c for k, c in counts.items() if k > 1000) + overflows
        out["over_1ms_pct"] = 100.0 * late / total
    out["n"] = float(total)
    if mx:
        out["max"] = mx_us
    return out


def _run_cyclictest(seconds: float) -> subprocess.CompletedProcess[str] | str:
    """cyclictest at FIFO 80, 4 ms interval, 1 us histogram; a reason when it cannot."""
    exe = shutil.which("cyclictest")
    if exe is None:
        return "not installed (apt-get install rt-tests)"
    loops = max(1, round(seconds * 1e9 / PERIOD_NS))
    cmd = [exe, "-t1", "-p80", "-i4000", "-l", str(loops), "-q", "-h", "100000"]
    try:
        done = subprocess.run(  # noqa: S603 - fixed arguments, a found executable
            cmd, capture_output=True, text=True, timeout=seconds + 30, check=False
        )
    except subprocess.TimeoutExpired:
        return "timed out"
    if done.returncode != 0:
        return f"failed: {done.stderr.strip()[:200]}"
    return done


def cyclictest(seconds: float) -> dict[str, float] | str:
    """Run cyclictest at FIFO 80, 4 ms interval; "not installed" without it."""
    done = _run_cyclictest(seconds)
    if not isinstance(done, subprocess.CompletedProcess):
        return done
    return parse_cyclictest(done.stdout)


def run(
    seconds: float = 10.0, load: bool = False, *, rt: bool = False, rounds: int = 0
) -> dict[str, Any]:
    """Both loops for ``seconds`` each (same trajectory), then cyclictest; with
    ``rounds``, the interleaved host comparison as well."""
    busy = None
    if load:
        busy = subprocess.Popen([sys.executable, "-c", _BUSY])  # noqa: S603
    try:
        setup = realtime_setup() if rt else None
        traj = trajectory(seconds)
        ours = _ours(traj)
        thesis = _thesis(traj)
        cyc = cyclictest(seconds)
        host = host_comparison(rounds) if rounds > 0 else None
    finally:
        if busy is not None:
            busy.kill()
            busy.wait()
    return {
        "seconds": seconds,
        "load": load,
        "cpus": os.cpu_count(),
        "clock": "clock_nanosleep" if ABSOLUTE_SLEEP else "time.sleep",
        "realtime": setup,
        "loops": [asdict(ours), asdict(thesis)],
        "cyclictest": cyc,
        "host_comparison": host,
    }


def _fmt(d: dict[str, float] | None, key: str) -> str:
    return "n/a" if d is None else f"{d[key]:.1f}"


def _paused(skipped: int | None) -> str:
    return "n/a" if skipped is None else str(skipped)


def format_table(result: dict[str, Any]) -> str:
    head = (
        f"{'loop':<30} {'Hz':>7} {'slip ms':>9} {'per p50':>8} {'per p99':>8} "
        f"{'per max':>8} {'late p50':>8} {'late p99':>8} {'p99.9':>8} {'late max':>9} "
        f"{'max/win':>7} {'empty':>6} {'paused':>6} {'CPU %':>6}"
    )
    lines = [f"servo loop, {result['seconds']} s each, load={result['load']}", head]
    for r in result["loops"]:
        p, lat = r["period_error_us"], r["lateness_us"]
        lines.append(
            f"{r['name']:<30} {r['rate_hz']:>7.1f} {r['slip_ms']:>9.1f} {p['p50']:>8.1f} "
            f"{p['p99']:>8.1f} {p['max']:>8.1f} {_fmt(lat, 'p50'):>8} {_fmt(lat, 'p99'):>8} "
            f"{_fmt(lat, 'p99.9'):>8} {_fmt(lat, 'max'):>9} {r['max_per_window']:>7} "
            f"{r['windows_without_command']:>6} {_paused(r['skipped_ticks']):>6} "
            f"{r['cpu_pct']:>6.1f}"
        )
    cyc = result["cyclictest"]
    if isinstance(cyc, dict):
        lines.append(
            "cyclictest FIFO 80, 4 ms: " + ", ".join(f"{k} {v:g}" for k, v in cyc.items()) + " (us)"
        )
    else:
        lines.append(f"cyclictest: {cyc}")
    host = result.get("host_comparison")
    if host:
        lines.append(_host_lines(host))
    lines.append(
        "period error and lateness in us; empty = 4 ms windows without a command; "
        "paused = ticks the loop waited out after stalls (slip = paused x 4 ms + < 1 tick)"
    )
    return "\n".join(lines)


def _host_lines(host: dict[str, Any]) -> str:
    def row(name: str, d: dict[str, float]) -> str:
        return (
            f"{name:<30} {d['p50']:>8.1f} {d['p99']:>8.1f} {d['p99.9']:>8.1f} "
            f"{d['max']:>9.1f} {d['over_1ms_pct']:>8.2f} {int(d['n']):>7}"
        )

    lines = [
        f"wake-up lateness, {host['rounds']} alternating {host['slice_s']:g} s slices (us)",
        f"{'':<30} {'p50':>8} {'p99':>8} {'p99.9':>8} {'max':>9} {'>1ms %':>8} {'n':>7}",
        row("absolute deadlines", host["ours_us"]),
    ]
    if "cyclictest_us" not in host:
        lines.append(f"cyclictest: {host['cyclictest']}")
        return "\n".join(lines)
    lines.append(row("cyclictest FIFO 80, 4 ms", host["cyclictest_us"]))
    lines.append(
        f"ours / cyclictest: p50 {host['ratio_p50']:.2f}x, p99 {host['ratio_p99']:.2f}x, "
        f"p99.9 {host['ratio_p99.9']:.2f}x; within 1.2x: {'yes' if host['within_1_2x'] else 'no'}"
    )
    return "\n".join(lines)


def to_json(result: dict[str, Any]) -> str:
    return json.dumps(result, indent=2, sort_keys=True)
