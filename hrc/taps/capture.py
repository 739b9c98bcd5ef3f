"""A session capture into an MCAP log (``hrc-robot capture-to-mcap``).

Every record of a pcap/pcapng session capture (docs/captures.md) becomes a
message on the channels the daemons' MCAP tap writes: glove reads (link type
147) go through a fresh ``GloveFramer`` exactly as live and each verified frame
is a ``/hrc/glove`` message; mocap records (148) are ``/hrc/mocap``; UDP
datagrams (IPv4 packets, 101, or any link layer hrc.capture.demux reads:
Ethernet, Linux cooked, loopback, IPv6) are decoded: FRAMEs on ``/hrc/frame``, CONTROL on
``/hrc/control``, and an explanation CONTROL also on ``/hrc/explanation`` (and
``/hrc/decision`` for its decision events). Times are the capture's (Unix ns).
What cannot be decoded is counted per reason, never fatal. MAC-trailed
datagrams are verified with ``key`` when given (a forged one is counted
``invalid_bad_trailer``), else decoded without verifying and counted
``unverified``.
"""

from __future__ import annotations

import dataclasses
import os
from collections import Counter
from typing import Any

from hrc import __version__
from hrc.capture import LINKTYPE_USER0, LINKTYPE_USER1, CaptureRecord, open_capture
from hrc.capture._stream import Warn
from hrc.capture.demux import PACKET_LINKTYPES, endpoint, udp_from_link
from hrc.errors import DecodeError
from hrc.fingers import FINGERS
from hrc.glove.framer import GloveFramer
from hrc.mocap.record import decode_mocap_record
from hrc.mocap.sample import MocapSample
from hrc.taps.base import TapContext
from hrc.taps.mcap import McapLog
from hrc.taps.records import AXES, clean, decision_message, finite, frame_message
from hrc.wire import ControlDatagram, Explanation, FrameDatagram, MarkerState, Trailer
from hrc.wire.observe import Check, decode_observed


def mocap_message(s: MocapSample) -> dict[str, Any]:
    return {
        "t_ns": s.t_ns,
        "frame": s.frame,
        "fingertip": {
            f: {a: finite(s.positions[3 * i + k]) for k, a in enumerate(AXES)}
            for i, f in enumerate(FINGERS)
        },
        "marker": {
            f: MarkerState(st).name.lower() for f, st in zip(FINGERS, s.states, strict=True)
        },
    }


def _control_message(src: str, dst: str, d: ControlDatagram) -> dict[str, Any]:
    msg = d.message
    return {
        "src": src,
        "dst": dst,
        "session_id": d.session_id,
        "seq": d.seq,
        "type": msg.TYPE,
        **{f.name: clean(getattr(msg, f.name)) for f in dataclasses.fields(msg)},
    }


def capture_to_mcap(
    capture: str | os.PathLike[str],
    out: str | os.PathLike[str],
    key: Trailer | None = None,
    *,
    warn: Warn | None = None,
) -> Counter[str]:
    """Write ``capture`` as an MCAP log at ``out``; the counts per topic and per defect.

    ``key``: a ``MacTrailer`` to verify MAC datagrams with (``--key FILE``).
    Datagrams are read from any link layer hrc.capture.demux reads. A truncated
    last record (a full disk) ends the log, is counted ``truncated`` and passed
    to ``warn``: every complete record before it is in the log.
    """
    counts: Counter[str] = Counter()
    ctx = TapContext(
        role="capture",
        name="capture",
        metadata={"source": {"capture": os.fspath(capture), "converter": f"hrc {__version__}"}},
    )
    framer = GloveFramer()

    def cut(warning: str) -> None:
        counts["truncated"] += 1
        if warn is not None:
            warn(warning)

    with open_capture(capture, warn=cut) as reader:
        log = McapLog(out, ctx, offset_ns=0)
        try:
            for rec in reader:
                counts["records"] += 1
                if rec.linktype == LINKTYPE_USER0:
                    for g in framer.feed(rec.data, rec.t_ns / 1e9):
                        msg = {
                            "pressure": dict(zip(FINGERS, g.pressures, strict=True)),
                            "missed": g.missed,
                            "resync": g.resync,
                        }
                        log.write("/hrc/glove", rec.t_ns, msg)
                elif rec.linktype == LINKTYPE_USER1:
                    try:
                        sample = decode_mocap_record(rec.data)
                    except DecodeError as exc:
                        counts[f"bad_mocap_{exc.reason}"] += 1
                        continue
                    log.write("/hrc/mocap", rec.t_ns, mocap_message(sample))
                elif rec.linktype in PACKET_LINKTYPES:
                    _datagram(log, rec, counts, key)
                else:
                    counts["other_linktype"] += 1
        finally:
            log.close()
    counts.update(log.counts)
    counts.update({f"glove_{k}": v for k, v in framer.counters.as_dict().items() if v})
    return counts


def _datagram(log: McapLog, rec: CaptureRecord, counts: Counter[str], key: Trailer | None) -> None:
    t_ns = rec.t_ns
    try:
        pkt = udp_from_link(rec.linktype, rec.data)
        seen = decode_observed(pkt.payload, key)
    except DecodeError as exc:
        counts[f"invalid_{exc.reason}"] += 1
        return
    if seen.check is Check.UNVERIFIED:
        counts["unverified"] += 1  # MAC datagram, no key here: shown, not authenticated
    elif seen.check is Check.MAC:
        counts["mac_verified"] += 1
    d = seen.datagram
    if isinstance(d, FrameDatagram):
        log.write("/hrc/frame", t_ns, frame_message(d))
        return
    src, dst = endpoint(pkt.src, pkt.sport), endpoint(pkt.dst, pkt.dport)
    log.write("/hrc/control", t_ns, _control_message(src, dst, d))
    msg = d.message
    if isinstance(msg, Explanation):
        record = {f.name: clean(getattr(msg, f.name)) for f in dataclasses.fields(msg)}
        log.write("/hrc/explanation", t_ns, record)
        if msg.event == "decision":
            dec = decision_message(msg.t_s, msg.gesture, msg.reason, [msg.gesture], [msg.prob])
            log.write("/hrc/decision", t_ns, dec)
