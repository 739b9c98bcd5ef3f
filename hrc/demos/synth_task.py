"""Synthetic hand-over demonstrations: grab, lift, move, place as labelled action segments.

Each demo is a person and the arm doing the same hand-over side by side, on the
robot's clock: rest, ``grab`` (reach the object, close on it), ``lift``,
``move`` (over to the place spot), ``place`` (lower, open), rest. Now and then
a grasp misses (``TaskSynthOptions.miss_rate``): the hand closes on nothing
(fingertips together, no pressure) and the gripper reaches its target with no
current, and the demo grabs again. That is what the haptic model has to learn:
the next action depends on how the last one ended, not only on its name.

Human side: fingertips (table frame, mm) from a palm path and a hand closure
through minimum-jerk keyframes, glove pressures from the contact (per-finger
gains, ±2 adc noise, clamped 0..255), at the glove's period with jitter. The
rows are written directly in the ``human.csv`` layout: this generator skips
the link model, framer and mocap pipeline of ``hrc.demos.synth`` (those are
tested there); its point is the action structure and the post-conditions.

Robot side: 250 Hz joint states through the matching joint-space keyframes,
inside the xArm 6 limits (checked). The haptic state at each action end goes
to ``actions.csv`` (``hrc.demos.actions``): joints, joint torques (zeros, as the
sim arm reports them), gripper position and current (0.3-0.5 A while holding
the object, ~0 otherwise).

Deterministic in (seed, index).
"""

from __future__ import annotations

import itertools
import math
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Final

import numpy as np
import numpy.typing as npt

from hrc.demos.actions import N_ROBOT_HAPTIC, ActionRecord, write_actions
from hrc.demos.format import CLOCK, HUMAN_COLUMNS, STAND, DemoMeta, Demonstration, write_demo
from hrc.demos.synth import GRIPPER_OPEN, Q_HOME
from hrc.errors import ConfigError
from hrc.glove.message import NOMINAL_PERIOD_S
from hrc.robot.servo.limits import JointLimits, check_limits

FloatArray = npt.NDArray[np.float64]

TASK_ACTIONS: Final[tuple[str, ...]] = ("grab", "lift", "move", "place")
ROBOT_DT: Final = 0.004
# Grasp pose of the arm (rad), lift offset, and the base angle of the place spot.
_GRASP_Q: Final = np.array([0.35, 0.3, -1.0, 0.0, 0.75, 0.35])
_LIFT_DQ: Final = np.array([0.0, -0.3, 0.15, 0.0, -0.15, 0.0])
_PLACE_J1: Final = -0.45
# Human hand (table frame, mm): rest palm, fingertips of the open hand, grasp point.
_HOME_MM: Final = np.array([0.0, -250.0, 30.0])
_TIPS: Final = np.array(
    [[-60.0, 35.0, -10.0], [-30.0, 90.0, -15.0], [-5.0, 100.0, -15.0],
     [20.0, 92.0, -15.0], [42.0, 75.0, -12.0]]
)
_GRASP_POINT: Final = np.array([-10.0, 70.0, -30.0])
_PALM_OFFSET: Final = np.array([0.0, -70.0, 70.0])
_LIFT_MM: Final = np.array([0.0, 0.0, 150.0])
_DOWN_MM: Final = np.array([0.0, 0.0, -15.0])
_GAINS: Final = np.array([1.0, 1.0, 0.9, 0.7, 0.5])
_FULL_SCALE: Final = 260.0
_HELD_CLOSURE: Final = 0.6  # the object stops the fingers here
_EPOCH: Final = datetime(2025, 3, 3, 9, 0, tzinfo=UTC)
_DURATIONS_S: Final[dict[str, tuple[float, float]]] = {
    "grab": (1.6, 2.4),
    "lift": (0.8, 1.2),
    "move": (1.4, 2.2),
    "place": (1.2, 1.6),
}


@dataclass(frozen=True)
class TaskSynthOptions:
    """What the generator may vary."""

    miss_rate: float = 0.25  # chance that a grasp misses (at most two misses a demo)
    rest_s: tuple[float, float] = (0.8, 1.5)
    noise_mm: float = 0.5
    joint_noise_rad: float = 2e-5
    glove_period_s: float = NOMINAL_PERIOD_S
    limits: JointLimits = field(default_factory=JointLimits)

    def __post_init__(self) -> None:
        if not 0.0 <= self.miss_rate < 1.0:
            raise ConfigError(f"must be in [0, 1), got {self.miss_rate}", key="miss_rate")
        lo, hi = self.rest_s
        if not (0.2 <= lo <= hi and math.isfinite(hi)):
            raise ConfigError(f"must be (min, max) with 0.2 <= min <= max, got {lo, hi}",
                              key="rest_s")


# A keyframe: (share of the action's duration, state). Human state: palm (3),
# closure, contact; robot state: 6 joints, gripper, gripper current.
Keys = list[tuple[float, FloatArray]]


@dataclass(frozen=True, eq=False)
class _Step:
    label: str
    start_s: float
    duration_s: float
    human: Keys
    robot: Keys

    @property
    def end_s(self) -> float:
        return self.start_s + self.duration_s


def _minjerk(u: FloatArray) -> FloatArray:
    u = np.clip(u, 0.0, 1.0)
    out: FloatArray = u * u * u * (10 - 15 * u + 6 * u * u)
    return out


def _track(steps: Sequence[_Step], t: FloatArray, side: str, rest: FloatArray,
           end: FloatArray) -> FloatArray:
    """States at times ``t`` (s from the demo start): keyframes joined by min-jerk,
    at rest before the first action and after the last."""
    out = np.tile(rest, (len(t), 1))
    out[t >= steps[-1].end_s] = end
    for st in steps:
        keys = st.human if side == "human" else st.robot
        inside = (t >= st.start_s) & (t < st.end_s)
        if not inside.any():
            continue
        u = (t[inside] - st.start_s) / st.duration_s
        seg = np.empty((int(inside.sum()), len(rest)))
        for (u0, a), (u1, b) in itertools.pairwise(keys):
            m = (u >= u0) & (u <= u1)
            s = _minjerk((u[m] - u0) / (u1 - u0))
            seg[m] = a + (b - a) * s[:, None]
        out[inside] = seg
    return out


def _rng(seed: int, index: int, stream: int) -> np.random.Generator:
    return np.random.default_rng([seed & 0xFFFFFFFF, zlib.crc32(b"handover"), index, stream])


def _plan(index: int, seed: int, opt: TaskSynthOptions) -> tuple[list[_Step], FloatArray,
                                                                FloatArray, float]:
    """The action steps, the human and robot rest states, and the demo's length (s)."""
    rng = _rng(seed, index, 0)
    obj = np.array([rng.uniform(-250.0, 0.0), rng.uniform(0.0, 150.0), 0.0])
    spot = np.array([rng.uniform(150.0, 350.0), rng.uniform(0.0, 200.0), 0.0])
    grasp_palm = obj + _PALM_OFFSET
    place_palm = spot + _PALM_OFFSET
    width = float(rng.uniform(150.0, 300.0))
    current = float(rng.uniform(0.3, 0.5))
    home_q = np.concatenate([Q_HOME + rng.uniform(-0.01, 0.01, 6), [GRIPPER_OPEN, 0.0]])
    grasp_q = _GRASP_Q + rng.uniform(-0.08, 0.08, 6)
    lift_q = grasp_q + _LIFT_DQ * rng.uniform(0.9, 1.1)
    over_q = lift_q.copy()
    over_q[0] = _PLACE_J1 + rng.uniform(-0.1, 0.1)
    place_q = over_q - _LIFT_DQ * rng.uniform(0.9, 1.1)
    misses = 0
    while misses < 2 and rng.random() < opt.miss_rate:
        misses += 1

    def h(palm: FloatArray, closure: float, contact: float) -> FloatArray:
        return np.concatenate([palm, [closure, contact]])

    def r(q: FloatArray, grip: float, amps: float) -> FloatArray:
        return np.concatenate([q, [grip, amps]])

    t = float(rng.uniform(*opt.rest_s))
    hs, rs = h(_HOME_MM, 0.0, 0.0), home_q
    steps: list[_Step] = []

    def add(label: str, hkeys: Keys, rkeys: Keys) -> None:
        nonlocal t, hs, rs
        d = float(rng.uniform(*_DURATIONS_S[label]))
        steps.append(_Step(label, t, d, [(0.0, hs), *hkeys], [(0.0, rs), *rkeys]))
        t += d
        hs, rs = hkeys[-1][1], rkeys[-1][1]

    for attempt in range(misses + 1):
        miss = attempt < misses
        grip = width - float(rng.uniform(10.0, 30.0)) if miss else width
        palm_end = grasp_palm + _DOWN_MM + (np.array([30.0, 0.0, 0.0]) if miss else 0.0)
        add(
            "grab",
            [(0.65, h(grasp_palm, 0.0, 0.0)),
             (1.0, h(palm_end, 1.0 if miss else _HELD_CLOSURE, 0.0 if miss else 1.0))],
            [(0.65, r(grasp_q, GRIPPER_OPEN, 0.0)),
             (1.0, r(grasp_q, grip, 0.0 if miss else current))],
        )
    add("lift", [(1.0, hs + np.concatenate([_LIFT_MM, [0.0, 0.0]]))],
        [(1.0, r(lift_q, width, current))])
    add("move", [(1.0, h(place_palm + _LIFT_MM + _DOWN_MM, _HELD_CLOSURE, 1.0))],
        [(1.0, r(over_q, width, current))])
    add("place",
        [(0.6, h(place_palm + _DOWN_MM, _HELD_CLOSURE, 1.0)), (1.0, h(place_palm, 0.0, 0.0))],
        [(0.6, r(place_q, width, current)), (1.0, r(place_q, GRIPPER_OPEN, 0.0))])
    total = t + float(rng.uniform(*opt.rest_s))
    return steps, h(_HOME_MM, 0.0, 0.0), home_q, total


@dataclass(frozen=True, eq=False)
class TaskDemo:
    """A generated hand-over: the demonstration (labelled) and its actions."""

    demo: Demonstration
    actions: tuple[ActionRecord, ...]

    @property
    def sentence(self) -> tuple[str, ...]:
        return tuple(a.label for a in self.actions)


def _human_rows(
    steps: Sequence[_Step], rest: FloatArray, total: float, t0: float, *,
    opt: TaskSynthOptions, rng: np.random.Generator,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(robot-clock times, human.csv rows, demo-relative times)."""
    n = math.floor(total / opt.glove_period_s)
    rel = np.arange(n) * opt.glove_period_s + rng.normal(0.0, 3e-4, n).clip(-2e-3, 2e-3)
    rel = np.sort(np.clip(rel, 0.0, total))
    rel = rel[np.concatenate([[True], np.diff(rel) > 1e-6])]
    state = _track(steps, rel, "human", rest, steps[-1].human[-1][1])
    palm, closure, contact = state[:, :3], state[:, 3], state[:, 4]
    scale = float(rng.uniform(0.85, 1.15))
    strength = float(rng.uniform(0.8, 1.2))
    tips = _TIPS * scale
    grasp = _GRASP_POINT * scale
    pos = palm[:, None, :] + tips[None] + (grasp - tips)[None] * (0.75 * closure)[:, None, None]
    pos += rng.normal(0.0, opt.noise_mm, pos.shape)
    base = rng.uniform(3.0, 15.0, 5)
    press = base + (_FULL_SCALE * strength * contact)[:, None] * _GAINS * rng.uniform(0.9, 1.1, 5)
    press = np.clip(np.rint(press) + rng.integers(-2, 3, press.shape), 0, 255)
    rows = np.zeros((len(rel), len(HUMAN_COLUMNS)))
    session = int(rng.integers(1, 2**31)) | 1
    offset = float(rng.uniform(-1_000.0, t0 - 1_000.0))  # robot clock - human clock (> 0 both)
    t_s = t0 + rel + rng.uniform(2e-4, 9e-4, len(rel))  # LAN delay on the way
    t_s = np.maximum.accumulate(t_s + np.arange(len(t_s)) * 1e-9)
    rows[:, 0] = session
    rows[:, 1] = np.arange(len(rel))
    rows[:, 2] = np.rint((t0 + rel - offset) * 1e9)
    rows[:, 3] = np.floor((t0 + rel) * 100.0) % 2**32
    rows[:, 4] = rng.uniform(0.0, 10.0, len(rel))
    rows[:, 5:20] = pos.reshape(len(rel), 15)
    rows[:, 20:25] = press
    return t_s, rows, rel


def synth_task_demo(index: int, seed: int, options: TaskSynthOptions | None = None) -> TaskDemo:
    """One hand-over demonstration in memory, labelled, with its actions."""
    opt = options or TaskSynthOptions()
    if index < 0:
        raise ConfigError(f"index must be >= 0, got {index}")
    steps, h_rest, r_rest, total = _plan(index, seed, opt)
    rng = _rng(seed, index, 1)
    t0 = float(rng.uniform(2_000.0, 90_000.0))
    h_t, rows, rel = _human_rows(steps, h_rest, total, t0, opt=opt, rng=rng)
    n = math.floor(total / ROBOT_DT) + 1
    r_rel: FloatArray = np.arange(n, dtype=np.float64) * ROBOT_DT
    r_state = _track(steps, r_rel, "robot", r_rest, steps[-1].robot[-1][1])
    q = r_state[:, :7].copy()
    q[:, :6] += rng.normal(0.0, opt.joint_noise_rad, (n, 6))
    q[:, 6] = np.round(q[:, 6], 1)
    check_limits(q, ROBOT_DT, opt.limits)
    amps = np.abs(r_state[:, 7] + rng.normal(0.0, 0.01, n))
    labels = [STAND] * len(rel)
    actions: list[ActionRecord] = []
    for st in steps:
        idx = np.flatnonzero((rel >= st.start_s) & (rel < st.end_s))
        if len(idx) == 0:
            raise ConfigError(f"action {st.label} got no human rows")
        for i in idx.tolist():
            labels[i] = st.label
        k = min(n - 1, round(st.end_s / ROBOT_DT))
        haptic = np.zeros(N_ROBOT_HAPTIC)
        haptic[:6] = q[k, :6]
        haptic[12] = q[k, 6]
        haptic[13] = amps[k]
        actions.append(ActionRecord(st.label, int(idx[0]), int(idx[-1]), t0 + st.end_s, haptic))
    meta = DemoMeta(
        gesture="handover",
        human_rate_hz=round((len(h_t) - 1) / float(h_t[-1] - h_t[0]), 3),
        robot_rate_hz=round(1.0 / ROBOT_DT, 3),
        clock=CLOCK,
        created=(_EPOCH + timedelta(seconds=int(rng.integers(0, 30_000_000)))).isoformat(),
        extra={"task": "handover"},
    )
    demo = Demonstration(meta, h_t, rows, t0 + r_rel, q, tuple(labels))
    return TaskDemo(demo, tuple(actions))


def task_demo_name(index: int) -> str:
    return f"handover_{index:03d}"


def synth_task_demos(
    out: str | Path, count: int, seed: int, options: TaskSynthOptions | None = None
) -> list[Path]:
    """Write ``count`` hand-over demos under ``out`` as ``handover_<NNN>/`` (labels.csv and
    actions.csv included: a task demonstration is labelled by its actions)."""
    if count < 1:
        raise ConfigError(f"count must be >= 1, got {count}")
    paths: list[Path] = []
    for i in range(count):
        td = synth_task_demo(i, seed, options)
        p = write_demo(Path(out) / task_demo_name(i), td.demo)
        write_actions(p, td.actions)
        paths.append(p)
    return paths
