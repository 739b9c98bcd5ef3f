"""Replaying the mocap frames of a capture (link type 148) as a live source.

Records of other link types (glove reads, datagrams) are skipped, so a whole
session capture replays. Samples are published at recorded timing
(``hrc.capture.areplay``, ``speed`` times faster) or as fast as possible.

* ``refill=False`` (default): each record's sample as recorded, so a replay
  shows exactly what the daemon sent. In real time its ``t_ns`` is restamped
  with this host's monotonic clock at release (a live daemon's staleness and
  clock mapping then work as with a live source); as fast as possible it
  keeps the recorded value (offline analysis sees the recording's times).
* ``refill=True``: records that carry their raw observation go through the
  shared pipeline again (this source's table frame and occlusion filler);
  those without one are published as recorded.

A record that does not decode is counted (``bad_records``) and skipped; a
truncated capture ends the replay with ``last_error`` set.
"""

from __future__ import annotations

import asyncio
import dataclasses
import time
from typing import Final

from hrc.capture import LINKTYPE_USER1, areplay, open_capture
from hrc.errors import CaptureError, DecodeError
from hrc.mocap.config import OcclusionConfig, ReplayMocapConfig
from hrc.mocap.record import decode_mocap_observation, decode_mocap_record
from hrc.mocap.source import MocapSource, ObservationCallback, SampleCallback
from hrc.mocap.table import TableFrame

# Records between yields to the loop when replaying as fast as possible.
_YIELD_EVERY: Final = 256


class ReplayMocapSource(MocapSource):
    """A capture's mocap records as samples (module docstring)."""

    name = "replay"

    def __init__(
        self,
        config: ReplayMocapConfig,
        *,
        table: TableFrame | None = None,
        occlusion: OcclusionConfig | None = None,
        on_sample: SampleCallback | None = None,
        on_observation: ObservationCallback | None = None,
    ) -> None:
        super().__init__(
            table=table, occlusion=occlusion, on_sample=on_sample, on_observation=on_observation
        )
        self.config = config
        self._c.update(records=0, skipped_records=0, bad_records=0)

    async def _stream(self) -> None:
        cfg = self.config
        self._connected()
        n = 0
        try:
            with open_capture(cfg.capture_path) as reader:
                async for record in areplay(reader, realtime=cfg.realtime, speed=cfg.speed):
                    if self._stopping.is_set():
                        return
                    if record.linktype != LINKTYPE_USER1:
                        self._c["skipped_records"] += 1
                        continue
                    self._c["records"] += 1
                    self._replay(record.data)
                    n += 1
                    if not cfg.realtime and n % _YIELD_EVERY == 0:
                        await asyncio.sleep(0)  # stay responsive at full speed
        except CaptureError as exc:
            # Records up to the damage were replayed; what follows cannot be read.
            self._error(f"capture {cfg.capture_path}: {exc}")

    def _replay(self, data: bytes) -> None:
        try:
            obs = decode_mocap_observation(data) if self.config.refill else None
            sample = decode_mocap_record(data) if obs is None else None
        except DecodeError as exc:
            self._c["bad_records"] += 1
            self._error(f"mocap record: {exc}")
            return
        restamp = time.monotonic_ns() if self.config.realtime else None
        if obs is not None:
            if restamp is not None:
                obs = dataclasses.replace(obs, t_ns=restamp)
            self._observe(obs)
            return
        assert sample is not None
        if restamp is not None:
            sample = dataclasses.replace(sample, t_ns=restamp)
        self._publish(sample)
