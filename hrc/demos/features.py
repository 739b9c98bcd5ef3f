"""The 21 intent features of a demonstration, built by the runtime's own FeatureBuilder.

Training reads features from here and the robot daemon builds them with
``hrc.robot.intent.features.FeatureBuilder.from_frame``; this module rebuilds
each recorded FRAME and feeds it to that same method in order, so the two
cannot differ (a session change restarts dt at 0, as at runtime).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from hrc.demos.format import (
    COL_FLAGS,
    COL_GLOVE_MISSED,
    COL_MOCAP_FRAME,
    COL_SEQ,
    COL_SESSION,
    COL_T_GLOVE,
    POSITIONS,
    PRESSURES,
    STATES,
    Demonstration,
)
from hrc.robot.intent.features import N_FEATURES, FeatureBuilder
from hrc.wire import FrameDatagram, FrameFlags, MarkerState


def frames(demo: Demonstration) -> list[FrameDatagram]:
    """The recorded FRAMEs. Fields the format does not keep (send time, mocap time,
    glove counter) are 0: no feature depends on them."""
    out: list[FrameDatagram] = []
    for row in demo.human.tolist():
        out.append(
            FrameDatagram(
                session_id=int(row[COL_SESSION]),
                seq=int(row[COL_SEQ]),
                t_send_ns=0,
                t_glove_ns=int(row[COL_T_GLOVE]),
                t_mocap_ns=0,
                mocap_frame=int(row[COL_MOCAP_FRAME]),
                glove_counter=0,
                pressures=tuple(int(v) for v in row[PRESSURES]),
                positions=tuple(float(v) for v in row[POSITIONS]),
                marker_states=tuple(MarkerState(int(v)) for v in row[STATES]),
                flags=FrameFlags(int(row[COL_FLAGS])),
                glove_missed=int(row[COL_GLOVE_MISSED]),
            )
        )
    return out


def intent_features(demo: Demonstration) -> npt.NDArray[np.float32]:
    """(T, 21) float32, raw (not normalised): FeatureBuilder.from_frame on each row."""
    builder = FeatureBuilder()
    out = np.empty((len(demo.human_t_s), N_FEATURES), dtype=np.float32)
    for i, frame in enumerate(frames(demo)):
        out[i] = builder.from_frame(frame)
    return out
