"""Whether a FRAME's hand data may start a robot response.

The human daemon fills short marker occlusions (up to its horizon, EXTRAPOLATED)
and then holds the last estimate (LOST); a missing or stale mocap sample is
flagged. The model still steps on such frames (its state follows the hand),
but held or missing data must never make the arm move: the decision policy
gets ``trusted=False`` and restarts its hold, so a gesture has to be seen
again, continuously, on live data.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Final

from hrc.wire import FrameFlags, MarkerState

UNTRUSTED_FLAGS: Final = FrameFlags.MOCAP_NONE | FrameFlags.MOCAP_STALE


def frame_trusted(flags: int, marker_states: Iterable[int]) -> bool:
    """False when mocap is missing or stale, or any fingertip is beyond the fill horizon."""
    if int(flags) & int(UNTRUSTED_FLAGS):
        return False
    return all(int(s) != MarkerState.LOST for s in marker_states)
