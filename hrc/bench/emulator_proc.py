"""A glove emulator in a process of its own, for ``bench daemon``.

Running it apart keeps its timing off the measuring process's GIL. It plays the
counting script, prints its pty path, and on SIGTERM writes when it wrote each
message (CLOCK_MONOTONIC seconds, system-wide) as JSON to the given file.
"""

from __future__ import annotations

import asyncio
import json
import signal
import sys

from hrc.bench.daemon import counting_script, message_index
from hrc.glove.emulator import GloveEmulator
from hrc.glove.message import NOMINAL_PERIOD_S


async def _main(seconds: float, out: str) -> None:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, stop.set)
    emu = GloveEmulator(counting_script(int(seconds / NOMINAL_PERIOD_S)))
    async with emu:
        print(emu.path, flush=True)
        await stop.wait()
        sent = {
            str(message_index(m.pressures)): m.t_sent
            for m in emu.messages
        }
    with open(out, "w", encoding="utf-8") as f:
        json.dump(sent, f)


if __name__ == "__main__":
    asyncio.run(_main(float(sys.argv[1]), sys.argv[2]))
