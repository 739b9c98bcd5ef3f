"""Held or missing hand data never starts a response (hrc.robot.intent.trust)."""

from __future__ import annotations

import numpy as np

from hrc.robot.intent.decision import DecisionPolicy
from hrc.robot.intent.trust import frame_trusted
from hrc.wire import FrameFlags, MarkerState

SEEN = (MarkerState.SEEN,) * 5


def test_the_rule() -> None:
    assert frame_trusted(FrameFlags.NONE, SEEN)
    assert frame_trusted(FrameFlags.GLOVE_RESYNC, (MarkerState.EXTRAPOLATED,) * 5)
    assert not frame_trusted(FrameFlags.MOCAP_STALE, SEEN)
    assert not frame_trusted(FrameFlags.MOCAP_NONE, SEEN)
    assert not frame_trusted(FrameFlags.NONE, (*SEEN[:4], MarkerState.LOST))


def test_untrusted_steps_never_trigger_and_restart_the_hold() -> None:
    p = DecisionPolicy(0.9, min_time_s=0.05, refractory_s=0.0)
    wave = np.array([0.0, 1.0, 0.0])
    t = 0.0
    for k in range(20):  # a clear wave, but on held data
        assert p.feed(t + k * 0.01, wave, trusted=False) is None
    assert p.counters.untrusted == 20 and p.counters.triggers == 0
    t = 0.2
    got = [p.feed(t + k * 0.01, wave) for k in range(10)]
    hits = [k for k, d in enumerate(got) if d is not None]
    assert hits and hits[0] >= 5  # the hold counts live data only
