"""The glove half of the end-to-end demo, on real code paths and no hardware.

An emulated glove on a real pty (with mild link faults) -> the serial transport
-> the framer -> FRAME datagrams over real UDP on 127.0.0.1 -> a receiver that
decodes and checks them. It prints a sample of frames and the counters, and
fails if any datagram did not decode or any frame was not one the glove sent.
"""

from __future__ import annotations

import asyncio
import os
import secrets
import socket
import time

from hrc.errors import DecodeError
from hrc.fingers import N_FINGERS
from hrc.glove.config import SerialLinkConfig
from hrc.glove.emulator import GloveEmulator
from hrc.glove.link_model import LinkFaults
from hrc.glove.message import GloveFrame
from hrc.glove.script import grab_release
from hrc.glove.serial_link import SerialGloveLink
from hrc.wire import FrameDatagram, FrameFlags, MarkerState, decode_frame, encode_frame


class _Receiver(asyncio.DatagramProtocol):
    def __init__(self) -> None:
        self.frames: list[FrameDatagram] = []
        self.errors = 0

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        try:
            self.frames.append(decode_frame(data))
        except DecodeError:
            self.errors += 1


async def run_demo(seconds: float = 5.0, every: int = 20, seed: int = 1) -> int:
    loop = asyncio.get_running_loop()
    session = secrets.randbits(32) | 1
    n_msgs = int(seconds / 0.0115) + 50
    script = grab_release(n_msgs, seed=seed)
    rx_transport, rx = await loop.create_datagram_endpoint(_Receiver, local_addr=("127.0.0.1", 0))
    rx_addr = rx_transport.get_extra_info("sockname")
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx.setblocking(False)
    seq = 0
    t_start = time.monotonic()

    def on_frame(fr: GloveFrame) -> None:
        nonlocal seq
        seq += 1
        t_glove = int((fr.time if fr.time is not None else time.monotonic()) * 1e9)
        dgram = FrameDatagram(
            session_id=session,
            seq=seq,
            t_send_ns=time.monotonic_ns(),
            t_glove_ns=t_glove,
            t_mocap_ns=0,
            mocap_frame=0,
            glove_counter=seq,
            pressures=fr.pressures,
            marker_states=(MarkerState.LOST,) * N_FINGERS,
            flags=FrameFlags.MOCAP_NONE | (FrameFlags.GLOVE_RESYNC if fr.resync else 0),
            glove_missed=fr.missed,
        )
        tx.sendto(encode_frame(dgram), rx_addr)
        if seq % every == 1:
            print(
                f"t={time.monotonic() - t_start:6.3f}s frame {seq:5d} pressure {list(fr.pressures)}"
                f"{'  (resync)' if fr.resync else ''}",
                flush=True,
            )

    faults = LinkFaults(byte_loss=1e-3, bit_flip=1e-3)
    async with GloveEmulator(script, faults=faults, seed=seed) as emu:
        link = SerialGloveLink(SerialLinkConfig(port=emu.path), on_frame)
        task = asyncio.create_task(link.run())
        await asyncio.sleep(seconds)
        link.stop()
        await asyncio.wait_for(task, 5)
        sent = {m.pressures for m in emu.messages}
        intact = sum(1 for m in emu.messages if m.intact)
    await asyncio.sleep(0.05)
    rx_transport.close()
    tx.close()
    wrong = sum(1 for f in rx.frames if f.pressures not in sent)
    c = link.counters
    print(
        f"\nglove: {len(emu.messages)} messages sent ({intact} intact), "
        f"{c['frames']} frames, {c['resyncs']} resyncs, {c['bytes_discarded']} bytes discarded"
    )
    print(
        f"udp: {len(rx.frames)} FRAME datagrams of {seq} decoded on 127.0.0.1:{rx_addr[1]}, "
        f"{rx.errors} undecodable, {wrong} with values the glove never sent"
    )
    ok = rx.errors == 0 and wrong == 0 and len(rx.frames) > 0
    print("demo: OK" if ok else "demo: FAILED", flush=True)
    return 0 if ok else 1


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(asyncio.run(run_demo(float(os.environ.get("HRC_DEMO_SECONDS", "5")))))
