"""Glove frame + newest mocap sample -> one FRAME datagram (sans-IO).

The glove sets the pace: every verified glove frame becomes a datagram carrying
the newest mocap sample as it is, with its own timestamp and frame number, so a
receiver sees the ages of both sources instead of data that looks fresher than
it is. A missing or stale mocap sample is flagged, never hidden.
"""

from __future__ import annotations

from typing import Final

from hrc.fingers import N_FINGERS
from hrc.glove.message import GloveFrame
from hrc.mocap.sample import MocapSample
from hrc.wire import FrameDatagram, FrameFlags, MarkerState, encode_frame
from hrc.wire.trailer import CRC32, Trailer

_LOST: Final = (MarkerState.LOST,) * N_FINGERS
_ZERO: Final = (0.0,) * (3 * N_FINGERS)
_U32: Final = 0xFFFFFFFF


class FrameBuilder:
    """Numbers FRAMEs of one session and encodes them once for every subscriber."""

    def __init__(self, session_id: int, *, stale_ns: int, trailer: Trailer = CRC32) -> None:
        if not 0 < session_id <= _U32:
            raise ValueError("session id must be a nonzero u32")
        self.session_id = session_id
        self.stale_ns = stale_ns
        self.trailer = trailer
        self.seq = 0
        self.glove_counter = 0
        self.counters = {"frames": 0, "mocap_none": 0, "mocap_stale": 0, "glove_gaps": 0}

    def build(
        self,
        glove: GloveFrame,
        t_glove_ns: int,
        mocap: MocapSample | None,
        t_send_ns: int,
    ) -> tuple[FrameDatagram, bytes]:
        self.seq = (self.seq + 1) & _U32
        self.glove_counter = (self.glove_counter + 1 + glove.missed) & _U32
        flags = FrameFlags.NONE
        if glove.resync:
            flags |= FrameFlags.GLOVE_RESYNC
        if glove.missed:
            self.counters["glove_gaps"] += 1
        if mocap is None:
            flags |= FrameFlags.MOCAP_NONE
            self.counters["mocap_none"] += 1
            positions, states, t_mocap, frame_no = _ZERO, _LOST, 0, 0
        else:
            positions, states = mocap.positions, mocap.states
            t_mocap, frame_no = mocap.t_ns, mocap.frame & _U32
            if t_glove_ns - t_mocap > self.stale_ns:
                flags |= FrameFlags.MOCAP_STALE
                self.counters["mocap_stale"] += 1
        dgram = FrameDatagram(
            session_id=self.session_id,
            seq=self.seq,
            t_send_ns=t_send_ns,
            t_glove_ns=t_glove_ns,
            t_mocap_ns=t_mocap,
            mocap_frame=frame_no,
            glove_counter=self.glove_counter,
            pressures=glove.pressures,
            positions=positions,
            marker_states=states,
            flags=flags,
            glove_missed=min(glove.missed, 255),
        )
        self.counters["frames"] += 1
        return dgram, encode_frame(dgram, self.trailer)
