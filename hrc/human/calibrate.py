"""``hrc-human calibrate``: the table frame from the four table markers.

Reads the mocap source of a daemon configuration without a table frame, averages
the four table markers over a second of frames (noise averages out; a marker
hidden in a frame leaves that frame out), computes the frame (docs/mocap.md:
origin at the centre, x along table1 -> table2, z up) and writes it as the
``[table]`` section of the same configuration, keeping the rest of the file.
"""

from __future__ import annotations

import asyncio
import dataclasses
import os

import numpy as np

from hrc.errors import TransportError
from hrc.human.config import HumanConfig, dump_table
from hrc.mocap.sample import MarkerObservation
from hrc.mocap.source import open_mocap_source
from hrc.mocap.table import TableFrame


async def measure_table(
    config: HumanConfig, *, seconds: float = 1.0, timeout_s: float = 10.0
) -> TableFrame:
    seen: list[np.ndarray] = []

    def on_observation(obs: MarkerObservation, _sample: object) -> None:
        if obs.table_markers is not None and np.isfinite(obs.table_markers).all():
            seen.append(np.asarray(obs.table_markers, dtype=np.float64))

    # Without a table frame, so the raw table markers come through untouched.
    source = open_mocap_source(
        config.mocap,
        table=TableFrame.identity(),
        occlusion=config.occlusion,
        on_observation=on_observation,
    )
    if source is None:
        raise TransportError('calibrate needs a mocap source ([mocap] kind is "none")')
    task = asyncio.create_task(source.run())
    loop = asyncio.get_running_loop()
    t_end = loop.time() + timeout_s
    first: float | None = None
    try:
        while loop.time() < t_end:
            await asyncio.sleep(0.05)
            if task.done():
                task.result()
                break
            if seen and first is None:
                first = loop.time()
            if first is not None and loop.time() - first >= seconds:
                break
    finally:
        source.stop()
        await asyncio.wait_for(task, 5)
    if not seen:
        raise TransportError(
            f"no frame showed all four table markers within {timeout_s:.0f} s "
            f"({getattr(source, 'last_error', None) or 'check the table subject and marker names'})"
        )
    mean = np.mean(np.stack(seen), axis=0)
    up = getattr(config.mocap, "up_axis", (0.0, 0.0, 1.0))
    return TableFrame.from_markers(mean[0], mean[1], mean[2], mean[3], up=up)


async def calibrate(
    path: str | os.PathLike[str], config: HumanConfig, *, seconds: float = 1.0
) -> TableFrame:
    table = await measure_table(dataclasses.replace(config, table=None), seconds=seconds)
    dump_table(path, table)
    return table
