"""``hrc-human doctor``: the glove PC before a session (checks in ``hrc.ops.doctor``).

The glove's device and its permissions, the Vicon SDK when the configuration
uses it, the CPU governor (glove read timestamps), this host's own daemon,
optionally the robot daemon, and the system clock. No robot-side imports.
"""

from __future__ import annotations

import asyncio

from hrc.errors import ConfigError, TransportError
from hrc.glove.config import BleLinkConfig, SerialLinkConfig
from hrc.human.config import HumanConfig, SimGloveConfig
from hrc.human.status_client import query_status, status_address
from hrc.ops.doctor import (
    Check,
    Level,
    check_cpu_governor,
    check_ntp,
    check_serial_device,
    check_vicon_sdk,
)
from hrc.security import client_trailer
from hrc.wire import CRC32, Trailer


def glove_check(cfg: HumanConfig) -> Check:
    g = cfg.glove
    if isinstance(g, SerialLinkConfig):
        return check_serial_device(g.port)
    if isinstance(g, SimGloveConfig):
        return Check("glove device", Level.OK, 'emulated glove on a pty (glove.kind = "sim")')
    if isinstance(g, BleLinkConfig):
        import importlib.util  # noqa: PLC0415

        if importlib.util.find_spec("bleak") is None:
            return Check(
                "glove device",
                Level.FAIL,
                "bleak is not installed",
                "/opt/hrc/bin/python -m pip install bleak",
            )
        return Check(
            "glove device",
            Level.OK,
            f"BLE glove {g.address or g.name} (bleak; BlueZ must be running)",
        )
    return Check("glove device", Level.OK, f"glove.kind = {g.kind!r}")


async def _status(
    name: str, host: str, port: int, fix: str, timeout_s: float, *, trailer: Trailer
) -> Check:
    try:
        st = await query_status(host, port, timeout_s=timeout_s, trailer=trailer)
    except TransportError as exc:
        return Check(name, Level.FAIL, str(exc), fix)
    keys = ("glove_rate_hz", "subscribers", "frames", "fault")
    shown = ", ".join(f"{k} {st.counters[k]!r}" for k in keys if k in st.counters)
    return Check(
        name, Level.OK, f"{host}:{port} up {st.uptime_s:.0f} s" + (f", {shown}" if shown else "")
    )


def human_checks(
    cfg: HumanConfig, *, peer: tuple[str, int] | None = None, timeout_s: float = 1.0
) -> list[Check]:
    out = [
        glove_check(cfg),
        check_vicon_sdk(cfg.mocap.kind == "vicon"),
        check_cpu_governor(),
    ]
    host, port = status_address(cfg.network)
    try:
        trailer = client_trailer(cfg.security)
    except ConfigError as exc:
        out.append(Check("key file", Level.FAIL, str(exc), "run doctor as the daemon's user"))
        trailer = CRC32  # still check the rest; a keyed daemon will not answer

    async def ask() -> list[Check]:
        got = [
            await _status(
                "this host's hrc-human",
                host,
                port,
                "systemctl start hrc-human (journalctl -u hrc-human for why it stopped)",
                timeout_s,
                trailer=trailer,
            )
        ]
        if got[0].level is not Level.OK:
            got[0] = Check(
                got[0].name, Level.WARN, got[0].found, got[0].fix
            )  # may be off on purpose
        if peer is not None:
            got.append(
                await _status(
                    "robot daemon",
                    peer[0],
                    peer[1],
                    f"start hrc-robot on {peer[0]}; it answers status from"
                    " loopback and its network.human_host only",
                    timeout_s,
                    trailer=trailer,
                )
            )
        return got

    out += asyncio.run(ask())
    out.append(check_ntp())
    return out


__all__ = ["glove_check", "human_checks"]
