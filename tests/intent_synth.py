"""Labelled intent sequences for the training/evaluation tests, straight from the
simulated hand (hrc.mocap.sim), at glove rate with jitter.

A demonstration is stand, one gesture, stand (thesis Algorithm 5.8: one gesture
per demo, the frames outside it are "stand"), or stand only. Features are built
here the way the robot sees them (fingertip xyz in the table frame + sensor
noise, glove pressures rounded and clamped to 0..255, seconds since the previous
sample), independently of hrc.demos.
"""

from __future__ import annotations

import random

import numpy as np

from hrc.learn.sequences import LabelledSequence
from hrc.mocap.sim import GestureSchedule, Segment

GLOVE_HZ = 87.0


def _segments(gesture: str, rng: random.Random, scale: float) -> list[Segment]:
    pre, post = rng.uniform(1.0, 2.0), rng.uniform(1.0, 2.0)
    stand_kw = {"speed": rng.uniform(0.2, 0.6), "amplitude": rng.uniform(2, 8), "hand_scale": scale}
    segs = [Segment("stand", 0.0, pre, **stand_kw)]  # type: ignore[arg-type]
    if gesture == "wave":
        hz = rng.uniform(1.0, 3.0)
        swing = min(rng.uniform(60.0, 150.0), 1200.0 / (2 * np.pi * hz))
        segs.append(
            Segment("wave", pre, rng.uniform(2.0, 4.0), speed=hz, amplitude=swing, hand_scale=scale)
        )
    elif gesture == "grab":
        segs.append(
            Segment(
                "grab",
                pre,
                rng.uniform(2.5, 4.0),
                speed=rng.uniform(0.8, 1.25),
                amplitude=rng.uniform(0.6, 1.4),
                target_mm=(rng.uniform(-350, 350), rng.uniform(-100, 250)),
                hand_scale=scale,
            )
        )
    else:
        segs.append(Segment("stand", pre, rng.uniform(2.0, 4.0), **stand_kw))  # type: ignore[arg-type]
    segs.append(Segment("stand", segs[-1].end_s, post, **stand_kw))  # type: ignore[arg-type]
    return segs


def demo(gesture: str, seed: int, *, noise_mm: float = 0.5) -> LabelledSequence:
    """One demonstration of ``gesture`` ("wave", "grab" or "stand")."""
    rng = random.Random(f"{gesture}/{seed}")
    schedule = GestureSchedule(tuple(_segments(gesture, rng, rng.uniform(0.85, 1.15))), seed)
    nrng = np.random.default_rng(seed)
    t: list[float] = []
    now = 0.0
    while now < schedule.duration_s:
        t.append(now)
        now += 1.0 / GLOVE_HZ + nrng.uniform(-0.001, 0.001)
    times = np.asarray(t)
    pos = np.stack([schedule.fingertips_table(x).ravel() for x in times])
    pos += nrng.normal(0.0, noise_mm, pos.shape)
    press = np.asarray([schedule.pressures_at(x) for x in times])
    press = np.clip(np.rint(press) + nrng.integers(-2, 3, press.shape), 0, 255)
    dt = np.concatenate([[0.0], np.diff(times)])
    feats = np.concatenate([pos, press, dt[:, None]], axis=1).astype(np.float32)
    labels = tuple(schedule.label_at(x) for x in times)
    return LabelledSequence(f"{gesture}-{seed}", feats, labels, times)


def demos(
    per_gesture: int,
    seed: int,
    gestures: tuple[str, ...] = ("wave", "grab", "stand"),
) -> list[LabelledSequence]:
    return [demo(g, seed * 1000 + k) for g in gestures for k in range(per_gesture)]
