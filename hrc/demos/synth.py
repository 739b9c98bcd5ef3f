"""Realistic synthetic demonstrations, written exactly as a recording would be.

Human side: a ``GestureSchedule`` of stand, one gesture, stand drives the
simulated hand (``SimHand``) and its glove script. The glove's bytes go
through the link model (period jitter, packetisation, host reads, mild byte
loss and bit flips) and the real ``GloveFramer``, with the silence ticks the
serial transport gives it; mocap observations at 100 Hz go through the real
``MocapPipeline`` (table calibration from the table markers, occlusion
filling); each glove frame becomes a FRAME with the newest mocap sample via
the daemon's own ``FrameBuilder``; the robot's ``FrameReceiver`` accepts it
after a LAN delay, on the robot's own monotonic clock. All in process, no
sockets: the same code as live, on simulated time.

Robot side: 250 Hz joint states of a smooth response (minimum-jerk segments)
that starts a human-like reaction delay after the gesture's onset: ``wave``
raises the arm and swings the base 2-3 times, ``grab`` reaches to a per-demo
goal, closes the gripper and retracts. Timing, amplitude and goal vary per
demo; every trajectory stays inside the xArm 6 position, speed and
acceleration limits (checked, not hoped for).

The output carries no mark of being synthetic. The ground truth (which rows
are the gesture) is ``truth_labels``; ``synth_demos(label_truth=True)`` writes
it as labels.csv, for tests only.
"""

from __future__ import annotations

import heapq
import math
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Final

import numpy as np
import numpy.typing as npt

from hrc.demos.format import (
    CLOCK,
    HUMAN_COLUMNS,
    STAND,
    DemoMeta,
    Demonstration,
    frame_row,
    write_demo,
)
from hrc.errors import ConfigError
from hrc.glove.framer import GloveFramer
from hrc.glove.link_model import LinkFaults, simulate_link
from hrc.glove.message import NOMINAL_PERIOD_S, GloveFrame
from hrc.human.frame_builder import FrameBuilder
from hrc.mocap.config import OcclusionConfig
from hrc.mocap.sample import MocapSample
from hrc.mocap.sim import GestureSchedule as Schedule
from hrc.mocap.sim import Segment, SimHand
from hrc.mocap.source import MocapPipeline
from hrc.robot.receiver import AcceptedFrame, FrameReceiver
from hrc.robot.servo.limits import JointLimits, check_limits

FloatArray = npt.NDArray[np.float64]

SYNTH_GESTURES: Final[tuple[str, ...]] = ("wave", "grab")
ROBOT_DT: Final = 0.004
#: Where the arm rests between responses (rad): upright, tool pointing down-forward.
Q_HOME: Final = np.array([0.0, -0.35, -0.75, 0.0, 1.1, 0.0])
GRIPPER_OPEN: Final = 850.0
# Wave pose relative to home (raised, wrist up) and the grasp pose of a grab.
_WAVE_DELTA: Final = np.array([0.0, -0.45, -0.55, 0.0, -0.55, 0.0])
_GRAB_GOAL: Final = np.array([0.35, 0.3, -1.0, 0.0, 0.75, 0.35])
# Share of the speed and acceleration limits a response may use.
_LIMIT_SHARE: Final = 0.5
_HUMAN_ADDR: Final = ("127.0.0.1", 47700)
# Recording dates are drawn after this (a fixed base keeps the output deterministic).
_EPOCH: Final = datetime(2025, 1, 6, 9, 0, tzinfo=UTC)


@dataclass(frozen=True)
class SynthOptions:
    """What the generator may vary; the defaults are the thesis set-up."""

    stand_s: tuple[float, float] = (2.0, 4.0)
    reaction_s: tuple[float, float] = (0.35, 0.8)
    glove_faults: LinkFaults = field(default_factory=LinkFaults.mild)
    mocap_rate_hz: float = 100.0
    occlusion_rate_hz: float = 0.5
    noise_mm: float = 0.5
    udp_loss: float = 1e-3
    #: One-way LAN delay range (s) and the glove period the firmware keeps.
    latency_s: tuple[float, float] = (0.00015, 0.0008)
    glove_period_s: float = NOMINAL_PERIOD_S
    joint_noise_rad: float = 2e-5
    limits: JointLimits = field(default_factory=JointLimits)

    def __post_init__(self) -> None:
        for name in ("stand_s", "reaction_s", "latency_s"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(hi) and 0 <= lo <= hi):
                raise ConfigError(
                    f"must be (min, max) with 0 <= min <= max, got {lo, hi}", key=name
                )
        if self.stand_s[0] < 0.5:
            raise ConfigError(
                "stands must last at least 0.5 s (rest is measured there)", key="stand_s"
            )


@dataclass(frozen=True)
class Plan:
    """Everything drawn for one demo before any simulation (cheap, deterministic)."""

    gesture: str
    schedule: Schedule
    person_seed: int
    human_t0_s: float  # human host clock at schedule time 0
    robot_offset_s: float  # robot clock - human clock
    reaction_s: float
    response: Response

    @property
    def gesture_segment(self) -> Segment:
        return self.schedule.segments[1]

    def robot_onset_s(self) -> float:
        """When the arm starts moving, robot clock."""
        seg = self.gesture_segment
        return self.human_t0_s + seg.start_s + self.robot_offset_s + self.reaction_s


@dataclass(frozen=True)
class Response:
    """A piecewise minimum-jerk 7-dim trajectory from rest to rest, plus a wave swing."""

    knots_s: tuple[float, ...]  # segment boundaries, from 0 (onset)
    poses: tuple[tuple[float, ...], ...]  # 7-dim pose at each knot
    swing: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)  # t0, t1, amp, hz

    @property
    def duration_s(self) -> float:
        return self.knots_s[-1]

    def at(self, u: FloatArray) -> FloatArray:
        """(len(u), 7) poses ``u`` seconds after onset (rest before and after)."""
        knots = np.asarray(self.knots_s)
        poses = np.asarray(self.poses)
        k = np.clip(np.searchsorted(knots, u, side="right") - 1, 0, len(knots) - 2)
        span = knots[k + 1] - knots[k]
        s = np.clip((u - knots[k]) / span, 0.0, 1.0)
        s = s * s * s * (10 - 15 * s + 6 * s * s)
        out: FloatArray = poses[k] + (poses[k + 1] - poses[k]) * s[:, None]
        t0, t1, amp, hz = self.swing
        if amp > 0:
            # A swing of whole cycles whose amplitude ramps in and out over half a
            # cycle each (min-jerk): position, speed and acceleration stay continuous.
            tau = u - t0
            ramp = 0.5 / hz
            e_in = np.clip(tau / ramp, 0.0, 1.0)
            e_out = np.clip((t1 - u) / ramp, 0.0, 1.0)
            env = np.minimum(e_in, e_out)
            env = env * env * env * (10 - 15 * env + 6 * env * env)
            inside = (u >= t0) & (u <= t1)
            wave = np.where(inside, amp * env * np.sin(2 * math.pi * hz * tau), 0.0)
            out[:, 0] += wave
            out[:, 5] += 0.4 * wave  # the wrist follows the base: a friendlier wave
        return out


def _min_time(dist: float, limits: JointLimits) -> float:
    """Shortest min-jerk duration for ``dist`` rad within a share of the limits."""
    v, a = limits.max_speed * _LIMIT_SHARE, limits.max_accel * _LIMIT_SHARE
    # Min-jerk peaks: speed 1.875 d / T, acceleration 5.7735 d / T^2.
    return max(1.875 * dist / v, math.sqrt(5.7735 * dist / a))


def _response(gesture: str, rng: np.random.Generator, limits: JointLimits) -> Response:
    home = np.append(Q_HOME + rng.uniform(-0.01, 0.01, 6), GRIPPER_OPEN)
    if gesture == "wave":
        up = home.copy()
        up[:6] += _WAVE_DELTA * rng.uniform(0.85, 1.15) + rng.uniform(-0.05, 0.05, 6)
        d = float(np.max(np.abs(up[:6] - home[:6])))
        t_up = max(float(rng.uniform(0.8, 1.2)), _min_time(d, limits))
        hz = float(rng.uniform(0.5, 0.9))
        cycles = int(rng.integers(2, 4))
        # Keep the swing's peak speed and acceleration (plus the wrist share) in bounds.
        amp = float(rng.uniform(0.2, 0.35))
        amp = min(amp, limits.max_speed * _LIMIT_SHARE / (2 * math.pi * hz))
        amp = min(amp, limits.max_accel * _LIMIT_SHARE / (2 * math.pi * hz) ** 2 / 2)
        t_swing = cycles / hz
        t_down = max(float(rng.uniform(0.8, 1.2)), _min_time(d, limits))
        knots = (0.0, t_up, t_up + t_swing, t_up + t_swing + t_down)
        poses = (home, up, up, home)
        swing = (t_up, t_up + t_swing, amp, hz)
        return Response(knots, tuple(tuple(float(v) for v in p) for p in poses), swing)
    if gesture == "grab":
        goal = np.append(_GRAB_GOAL + rng.uniform(-0.08, 0.08, 6), GRIPPER_OPEN)
        closed = goal.copy()
        closed[6] = float(rng.uniform(150.0, 300.0))
        back = home.copy()
        back[6] = closed[6]  # it holds the object on the way back
        d = float(np.max(np.abs(goal[:6] - home[:6])))
        t_reach = max(float(rng.uniform(1.2, 1.8)), _min_time(d, limits))
        t_pause = float(rng.uniform(0.1, 0.3))
        t_close = float(rng.uniform(0.6, 1.0))
        t_hold = float(rng.uniform(0.2, 0.4))
        t_back = max(float(rng.uniform(1.2, 1.8)), _min_time(d, limits))
        durations = (t_reach, t_pause, t_close, t_hold, t_back)
        grab_knots = tuple(float(v) for v in np.concatenate([[0.0], np.cumsum(durations)]))
        grab_poses = (home, goal, goal, closed, closed, back)
        return Response(grab_knots, tuple(tuple(float(v) for v in p) for p in grab_poses))
    raise ConfigError(f"gesture must be one of {SYNTH_GESTURES}, got {gesture!r}")


def _demo_rng(seed: int, gesture: str, index: int, stream: int) -> np.random.Generator:
    # zlib.crc32: a stable hash of the name (Python's hash() is salted per process).
    return np.random.default_rng([seed & 0xFFFFFFFF, zlib.crc32(gesture.encode()), index, stream])


def plan_demo(gesture: str, index: int, seed: int, options: SynthOptions | None = None) -> Plan:
    """Draw one demo's schedule, clocks, reaction and response (no simulation)."""
    opt = options or SynthOptions()
    if gesture not in SYNTH_GESTURES:
        raise ConfigError(f"gesture must be one of {SYNTH_GESTURES}, got {gesture!r}")
    if index < 0:
        raise ConfigError(f"index must be >= 0, got {index}")
    rng = _demo_rng(seed, gesture, index, 0)
    # One demonstrator per seed (hand size); each demo a fresh take of their drift.
    scale = float(np.random.default_rng([seed & 0xFFFFFFFF, 1]).uniform(0.85, 1.15))
    stand1 = float(rng.uniform(*opt.stand_s))
    stand2 = float(rng.uniform(*opt.stand_s))

    def stand(start: float, dur: float) -> Segment:
        return Segment(
            "stand",
            start,
            dur,
            speed=float(rng.uniform(0.2, 0.6)),
            amplitude=float(rng.uniform(2.0, 8.0)),
            hand_scale=scale,
        )

    first = stand(0.0, stand1)
    if gesture == "wave":
        hz = float(rng.uniform(1.0, 3.0))
        swing = min(float(rng.uniform(60.0, 150.0)), 1200.0 / (2 * math.pi * hz))
        g = Segment(
            "wave",
            stand1,
            float(rng.uniform(2.0, 4.0)),
            speed=hz,
            amplitude=swing,
            hand_scale=scale,
        )
    else:
        g = Segment(
            "grab",
            stand1,
            float(rng.uniform(2.5, 4.0)),
            speed=float(rng.uniform(0.8, 1.25)),
            amplitude=float(rng.uniform(0.6, 1.4)),
            target_mm=(float(rng.uniform(-350.0, 350.0)), float(rng.uniform(-100.0, 250.0))),
            hand_scale=scale,
        )
    person_seed = int(rng.integers(0, 2**31))
    reaction = float(rng.uniform(*opt.reaction_s))
    response = _response(gesture, _demo_rng(seed, gesture, index, 1), opt.limits)
    # The recording goes on until the arm has rested a while, whatever the hand did.
    robot_done = reaction + response.duration_s + opt.stand_s[0]
    stand2 = max(stand2, robot_done - g.duration_s)
    schedule = Schedule((first, g, stand(g.end_s, stand2)), person_seed)
    human_t0 = float(rng.uniform(2_000.0, 90_000.0))
    offset = float(rng.uniform(-1_000.0, 50_000.0))
    return Plan(
        gesture=gesture,
        schedule=schedule,
        person_seed=person_seed,
        human_t0_s=human_t0,
        robot_offset_s=offset,
        reaction_s=reaction,
        response=response,
    )


@dataclass(frozen=True, eq=False)
class SynthDemo:
    """A generated demo, its plan, the FRAMEs as received and the true labels."""

    demo: Demonstration
    plan: Plan
    accepted: tuple[AcceptedFrame, ...]
    truth: tuple[str, ...]


def _ns(t_s: float) -> int:
    return round(t_s * 1e9)


class _HumanSide:
    """The human daemon's data path on simulated time (module docstring)."""

    def __init__(self, plan: Plan, opt: SynthOptions, rng: np.random.Generator) -> None:
        self.plan, self.opt, self.rng = plan, opt, rng
        session = int(rng.integers(1, 2**32)) | 1
        self.builder = FrameBuilder(session, stale_ns=100_000_000)
        self.framer = GloveFramer(period_s=opt.glove_period_s)
        self.pipeline = MocapPipeline(None, OcclusionConfig())
        self.latest: MocapSample | None = None
        self.sent: list[tuple[int, bytes]] = []  # (robot receive ns, datagram)

    def emit(self, frames: list[GloveFrame], t_now: float) -> None:
        for frame in frames:
            assert frame.time is not None
            t_glove = int(frame.time * 1e9)  # what HumanDaemon.on_glove_frame does
            t_send = _ns(t_now + float(self.rng.uniform(20e-6, 120e-6)))
            _, data = self.builder.build(frame, t_glove, self.latest, t_send)
            if self.rng.random() < self.opt.udp_loss:
                continue
            delay = float(self.rng.uniform(*self.opt.latency_s))
            recv = _ns(t_send / 1e9 + self.plan.robot_offset_s + delay)
            self.sent.append((recv, data))

    def run(self) -> None:
        plan, opt, rng = self.plan, self.opt, self.rng
        h0 = plan.human_t0_s
        duration = plan.schedule.duration_s
        hand = SimHand(
            plan.schedule,
            plan.person_seed,
            noise_mm=opt.noise_mm,
            occlusion_rate_hz=opt.occlusion_rate_hz,
            loop=False,
        )
        script = plan.schedule.glove_script(opt.glove_period_s)
        glove_start = float(rng.uniform(0.0, opt.glove_period_s))
        link = simulate_link(
            script,
            faults=opt.glove_faults,
            seed=int(rng.integers(0, 2**31)),
            t0=h0 + glove_start,
            period_s=opt.glove_period_s,
        )
        # Events in time order: (host time s, kind, payload). The mocap client starts
        # first (as the daemon does); it wakes a little late now and then.
        events: list[tuple[float, int, int, bytes]] = []
        period = 1.0 / opt.mocap_rate_hz
        n_mocap = math.ceil((duration + 0.1) / period)
        lateness = rng.exponential(0.0003, n_mocap)
        for k in range(n_mocap):
            t_sched = -0.05 + k * period
            events.append((h0 + t_sched + float(lateness[k]), 0, k, b""))
        for i, (t, data) in enumerate(link.reads):
            events.append((t, 1, i, data))
        events.sort(key=lambda e: (e[0], e[1], e[2]))
        tick_due: float | None = None
        for t, kind, k, data in events:
            if tick_due is not None and tick_due <= t:
                self.emit(self.framer.tick(tick_due), tick_due)
                tick_due = None
            if kind == 0:
                t_sched = -0.05 + k * period
                obs = hand.observation(t_sched, k + 1, _ns(t))
                sample = self.pipeline.process(obs)
                if sample is not None:
                    self.latest = sample
                continue
            self.emit(self.framer.feed(data, t), t + 30e-6)
            tick_due = None
            if self.framer.pending:
                tick_due = t + self.framer.silence_s
        if tick_due is not None:
            self.emit(self.framer.tick(tick_due), tick_due)
        self.emit(self.framer.flush(), events[-1][0] + 0.01 if events else h0)


def _human_rows(accepted: Sequence[AcceptedFrame]) -> tuple[FloatArray, FloatArray]:
    t = np.array([a.recv_ns / 1e9 for a in accepted], dtype=np.float64)
    rows = np.empty((len(accepted), len(HUMAN_COLUMNS)), dtype=np.float64)
    for i, a in enumerate(accepted):
        rows[i] = frame_row(a.frame)
    return t, rows


def _robot_rows(
    plan: Plan, opt: SynthOptions, t_first: float, t_last: float, rng: np.random.Generator
) -> tuple[FloatArray, FloatArray]:
    start = t_first - float(rng.uniform(0.0, 0.05))
    end = t_last + float(rng.uniform(0.0, 0.05))
    n = math.floor((end - start) / ROBOT_DT) + 1
    # The servo loop's tick times: on an absolute grid with a few µs of wake-up jitter.
    t = start + np.arange(n) * ROBOT_DT + rng.normal(0.0, 15e-6, n).clip(-0.001, 0.001)
    q = plan.response.at(t - plan.robot_onset_s())
    q[:, :6] += rng.normal(0.0, opt.joint_noise_rad, (n, 6))
    q[:, 6] = np.round(q[:, 6], 1)
    check_limits(q, ROBOT_DT, opt.limits)
    return t, q


def truth_labels_at(plan: Plan, t_glove_ns: npt.ArrayLike) -> tuple[str, ...]:
    """The true label of each human row, from its glove time (human clock, ns)."""
    t = np.asarray(t_glove_ns, dtype=np.float64) / 1e9 - plan.human_t0_s
    seg = plan.gesture_segment
    return tuple(plan.gesture if seg.start_s <= x < seg.end_s else STAND for x in t.tolist())


def truth_labels(
    demo: Demonstration, gesture: str, index: int, seed: int, options: SynthOptions | None = None
) -> tuple[str, ...]:
    """Ground truth of demo ``index`` of ``gesture`` generated with ``seed`` (test-only)."""
    return truth_labels_at(plan_demo(gesture, index, seed, options), demo.t_glove_ns)


def synth_demo(
    gesture: str, index: int, seed: int, options: SynthOptions | None = None
) -> SynthDemo:
    """Generate one demonstration in memory (module docstring)."""
    opt = options or SynthOptions()
    plan = plan_demo(gesture, index, seed, opt)
    rng = _demo_rng(seed, gesture, index, 2)
    human = _HumanSide(plan, opt, rng)
    human.run()
    receiver = FrameReceiver(_HUMAN_ADDR)
    accepted: list[AcceptedFrame] = []
    # Datagrams arrive in receive-time order (a LAN may reorder, the receiver drops those).
    for recv, data in heapq.nsmallest(len(human.sent), human.sent, key=lambda x: x[0]):
        got = receiver.receive(data, _HUMAN_ADDR, recv)
        if isinstance(got, AcceptedFrame):
            accepted.append(got)
    if len(accepted) < 2:
        raise ConfigError("the simulated session produced fewer than 2 frames")
    h_t, rows = _human_rows(accepted)
    r_t, q = _robot_rows(plan, opt, float(h_t[0]), float(h_t[-1]), rng)
    table = human.pipeline.table
    meta = DemoMeta(
        gesture=gesture,
        human_rate_hz=round((len(h_t) - 1) / float(h_t[-1] - h_t[0]), 3),
        robot_rate_hz=round((len(r_t) - 1) / float(r_t[-1] - r_t[0]), 3),
        clock=CLOCK,
        calibration={"table": table.to_toml_dict()} if table is not None else {},
        created=(_EPOCH + timedelta(seconds=int(rng.integers(0, 30_000_000)))).isoformat(),
    )
    demo = Demonstration(meta, h_t, rows, r_t, q, None)
    truth = truth_labels_at(plan, rows[:, 2])
    return SynthDemo(demo, plan, tuple(accepted), truth)


def demo_name(gesture: str, index: int) -> str:
    return f"{gesture}_{index:03d}"


def synth_demos(
    out: Path,
    gestures: Sequence[str],
    per_gesture: int,
    seed: int,
    *,
    options: SynthOptions | None = None,
    label_truth: bool = False,
    on_demo: Callable[[int, int, Path], None] | None = None,
) -> list[Path]:
    """Write ``per_gesture`` demos of each gesture under ``out`` as ``<gesture>_<NNN>/``;
    ``on_demo(done, total, path)`` after each (progress).

    Deterministic in ``seed``: demo ``i`` of a gesture is the same whatever else
    is generated. ``label_truth`` also writes the true labels.csv (tests only: a
    recording has no labels until someone labels it).
    """
    if per_gesture < 1:
        raise ConfigError(f"per_gesture must be >= 1, got {per_gesture}")
    for g in gestures:
        if g not in SYNTH_GESTURES:
            raise ConfigError(f"gesture must be one of {SYNTH_GESTURES}, got {g!r}")
    paths: list[Path] = []
    for g in gestures:
        for i in range(per_gesture):
            s = synth_demo(g, i, seed, options)
            demo = s.demo.with_labels(s.truth) if label_truth else s.demo
            paths.append(write_demo(Path(out) / demo_name(g, i), demo))
            if on_demo is not None:
                on_demo(len(paths), len(gestures) * per_gesture, paths[-1])
    return paths
