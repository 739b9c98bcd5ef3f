"""Decode a recorded glove stream (capture or raw dump) through the live framer."""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass

from hrc.capture import LINKTYPE_USER0, iter_raw_chunks, open_capture, sniff_format
from hrc.capture._stream import Warn
from hrc.errors import CaptureError
from hrc.glove.framer import GloveFramer
from hrc.glove.message import GloveFrame


@dataclass(frozen=True, slots=True)
class DecodedFrame:
    frame: GloveFrame
    #: Capture timestamp (s) of the read that completed the frame; None for raw dumps.
    t: float | None


def is_capture(path: str | os.PathLike[str]) -> bool:
    with open(path, "rb") as f:
        return sniff_format(f.read(4)) is not None


def decode_glove_file(
    path: str | os.PathLike[str],
    framer: GloveFramer | None = None,
    *,
    raw: bool | None = None,
    warn: Warn | None = None,
) -> Iterator[DecodedFrame]:
    """Frames of a glove capture (pcap/pcapng, link type 147) or raw byte dump.

    A capture's records are reads with their timestamps, so the framer uses the
    silences between bursts; a raw dump has no timing (see docs/glove-framing.md).
    ``warn``: told about a truncated last record, which then ends the reads
    instead of raising ``CaptureError``.
    """
    framer = framer or GloveFramer()
    if raw is None:
        raw = not is_capture(path)
    if raw:
        for chunk in iter_raw_chunks(path):
            for fr in framer.feed(chunk):
                yield DecodedFrame(fr, None)
        for fr in framer.flush():
            yield DecodedFrame(fr, None)
        return
    ends: list[tuple[int, float]] = []  # (stream offset after the read, its time)
    total = 0
    for rec in open_capture(path, warn=warn):
        if rec.linktype != LINKTYPE_USER0:
            continue  # other streams in a pcapng session capture
        total += len(rec.data)
        ends.append((total, rec.t))
        for fr in framer.feed(rec.data, rec.t):
            yield DecodedFrame(fr, fr.time)
    last = ends[-1][1] if ends else None
    for fr in framer.flush():
        yield DecodedFrame(fr, fr.time if fr.time is not None else last)
    if not ends:
        raise CaptureError("no_glove_records", f"{os.fspath(path)} has no link type 147 records")
