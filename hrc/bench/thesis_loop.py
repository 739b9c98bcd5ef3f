"""The thesis' human workstation loop (Source Code 2), for ``bench daemon`` only.

Sequential and request/response, as the thesis ran it: wait for the robot's
``'0'``, read the mocap system (Vicon's GetFrame blocks until its next 100 Hz
frame: simulated by sleeping to the next 10 ms boundary), then read the glove
(``read_BT``: a blocking read of 12 bytes per 10 ms elapsed, newest message by
``rfind(255)``), pack ``<27f5B`` and send. Kept faithful on purpose, defects
included; never use it for real work (FIELD-NOTES section 2).
"""

from __future__ import annotations

import argparse
import socket
import struct
import time
from collections.abc import Sequence

import serial

_PACK = struct.Struct("<27f5B")


def run(port: str, udp_port: int) -> None:
    ser = serial.Serial(port, 115200, timeout=1.0)
    ser.write(b"1")
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", udp_port))
    last_read = time.perf_counter()
    while True:
        msg, peer = sock.recvfrom(16)
        if msg != b"0":
            break
        # read_vicon: GetFrame in ServerPush mode returns with the next frame.
        now = time.perf_counter()
        time.sleep(0.010 - (now % 0.010))
        # read_BT, as written.
        n = 12 * max(int((time.perf_counter() - last_read) / 0.010) + 1, 1)
        buf = bytearray()
        while len(buf) < n:
            chunk = ser.read(n - len(buf))
            if not chunk:
                break
            buf.extend(chunk)
        last_read = time.perf_counter()
        idx = buf[: buf.rfind(255)].rfind(255)
        p = bytes(buf[idx + 1 : idx + 6]).ljust(5, b"\x00")
        sock.sendto(_PACK.pack(*([0.0] * 27), *p), peer)
    ser.close()
    sock.close()


def main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("port")
    ap.add_argument("udp_port", type=int)
    a = ap.parse_args(argv)
    run(a.port, a.udp_port)


if __name__ == "__main__":
    main()
