"""Replay the FRAMEs of a capture into a robot daemon, as the human daemon sent them.

The replayer binds the human daemon's address and sends each recorded FRAME
datagram, unchanged, to the robot daemon at its recorded time (or faster), so
the daemon runs its real path: socket, validation, one LSTM step per FRAME,
the decision policy, the servo process. What the robot daemon sends back
(subscriptions, pings) is received and counted, never answered: a capture
cannot answer.

FRAMEs sealed with a MAC are replayed too: verified when a ``key`` is given
(a forged one is skipped and counted), else sent unverified (counted
``unverified``) -- the robot daemon checks them itself, which is how a
forged capture is tested against it.
"""

from __future__ import annotations

import asyncio
import os
from collections.abc import Iterator
from dataclasses import dataclass

from hrc.capture import CaptureRecord, open_capture
from hrc.capture.demux import PACKET_LINKTYPES, UdpDemux
from hrc.capture.replay import areplay
from hrc.errors import DecodeError, HrcError, TransportError
from hrc.wire import FrameDatagram, Trailer
from hrc.wire.observe import Check, decode_observed


@dataclass
class ReplayStats:
    frames: int = 0
    skipped: int = 0  # records that are not FRAMEs from the human daemon
    received: int = 0  # datagrams the robot daemon sent to the "human daemon"
    unverified: int = 0  # MAC FRAMEs replayed without a key to check them
    bad_trailer: int = 0  # MAC FRAMEs a given key rejected (not replayed)
    #: The capture ended mid-record (a full disk): what was cut; "" if it ended cleanly.
    truncated: str = ""


def capture_frames(
    path: str | os.PathLike[str],
    human_port: int | None = None,
    *,
    key: Trailer | None = None,
    stats: ReplayStats | None = None,
) -> Iterator[tuple[CaptureRecord, bytes]]:
    """(record, FRAME datagram) for each FRAME the human daemon sent in ``path``;
    ``human_port`` None = the source port of the first FRAME. CRC-32 and MAC
    FRAMEs both count; ``key`` verifies MAC ones; ``stats`` counts what was
    unverified or rejected. Any link layer hrc.capture.demux reads will do; a
    truncated last record ends the FRAMEs (``stats.truncated`` says so)."""
    st = stats if stats is not None else ReplayStats()
    port = human_port
    demux = UdpDemux()

    def cut(warning: str) -> None:
        st.truncated = warning

    with open_capture(path, warn=cut) as reader:
        for rec in reader:
            pkt = demux.feed(rec)
            if pkt is None:
                st.skipped += rec.linktype in PACKET_LINKTYPES  # glove/mocap: not skipped
                continue
            try:
                seen = decode_observed(pkt.payload, key)
            except DecodeError as exc:
                if exc.reason in {"bad_trailer", "unknown_key"} and key is not None:
                    st.bad_trailer += 1
                else:
                    st.skipped += 1
                continue
            except ValueError:
                st.skipped += 1
                continue
            if not isinstance(seen.datagram, FrameDatagram):
                continue
            if port is None:
                port = pkt.sport
            if pkt.sport == port:
                if seen.check is Check.UNVERIFIED:
                    st.unverified += 1
                yield rec, pkt.payload


class _Sink(asyncio.DatagramProtocol):
    def __init__(self, stats: ReplayStats) -> None:
        self.stats = stats

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.stats.received += 1


async def replay_frames(
    path: str | os.PathLike[str],
    robot: tuple[str, int],
    *,
    bind: tuple[str, int],
    human_port: int | None = None,
    realtime: bool = True,
    speed: float = 1.0,
    key: Trailer | None = None,
) -> ReplayStats:
    """Send the capture's FRAMEs from ``bind`` (the address the robot daemon
    expects its human daemon at) to ``robot``."""
    stats = ReplayStats()
    loop = asyncio.get_running_loop()
    try:
        transport, _ = await loop.create_datagram_endpoint(lambda: _Sink(stats), local_addr=bind)
    except OSError as exc:
        raise TransportError(f"cannot bind {bind[0]}:{bind[1]}: {exc.strerror or exc}") from exc
    payloads: dict[int, bytes] = {}
    records: list[CaptureRecord] = []
    for i, (rec, payload) in enumerate(capture_frames(path, human_port, key=key, stats=stats)):
        records.append(CaptureRecord(rec.t_ns, rec.linktype, i.to_bytes(8, "little")))
        payloads[i] = payload
    if not records:
        transport.close()
        raise HrcError(f"{os.fspath(path)}: no FRAME datagram in the capture")
    try:
        async for rec in areplay(records, realtime=realtime, speed=speed):
            transport.sendto(payloads[int.from_bytes(rec.data, "little")], robot)
            stats.frames += 1
            if not realtime:
                await asyncio.sleep(0)
    finally:
        transport.close()
    return stats
