"""Point the unmodified xarm-python-sdk at an emulator's ports, and guard
against the SDK's Unix-socket shortcut.

The SDK connects to the ports in ``xarm.core.config.x_config.XCONF.SocketConf``
(process-wide class attributes, read at connect time), so pointing it elsewhere
is a matter of setting them before ``XArmAPI(...)``. On Linux the SDK first tries
``/tmp/xarmcontroller_uds_<port>`` if that file exists, *for any IP*: a stray
file would silently redirect a test (or a real robot run) to whatever listens
there, so tests refuse to run while one exists.

One more thing has to follow the ports: SDK 1.18 picks the class that mirrors
a report packet (``xarm.x3.report.ReportDataStructure.create``) by the literal
port number (30001/30002/30003) and gets ``None`` for any other port, after
which every report packet raises before the SDK parses it (no mode, state,
angles or error callbacks). ``point_sdk_at`` therefore maps the pointed report
ports to their standard numbers in that one lookup; the SDK's code is not
changed and everything on the wire is the SDK's own.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hrc.errors import HrcError

UDS_DIR = Path("/tmp")  # noqa: S108 - the SDK's fixed location, which we only inspect
UDS_GLOB = "xarmcontroller_uds_*"

# Pointed report port -> the standard port number the SDK's lookup knows.
_report_port_map: dict[int, int] = {}
_lookup_installed = False


@dataclass(frozen=True)
class XArmPorts:
    """The TCP ports of one controller (real or emulated)."""

    control: int = 502
    normal: int = 30001
    rich: int = 30002
    real: int = 30003

    def as_dict(self) -> dict[str, int]:
        return {
            "control": self.control,
            "normal": self.normal,
            "rich": self.rich,
            "real": self.real,
        }

    def check(self) -> None:
        """Ports the SDK can tell apart: it takes a port equal to the control
        port or the control port + 1 (port 503) for a control socket."""
        reports = (self.normal, self.rich, self.real)
        if any(p in (self.control, self.control + 1) for p in reports):
            raise HrcError(
                f"report ports {reports} must differ from the control port {self.control} "
                f"and {self.control + 1} (the SDK treats those as control sockets)"
            )


STANDARD_PORTS = XArmPorts()


def _set_report_lookup(ports: XArmPorts) -> None:
    """Let ``ReportDataStructure.create`` find the structure for ``ports``."""
    global _lookup_installed  # noqa: PLW0603 - one process-wide shim, installed once
    _report_port_map.clear()
    _report_port_map.update(
        {
            ports.normal: STANDARD_PORTS.normal,
            ports.rich: STANDARD_PORTS.rich,
            ports.real: STANDARD_PORTS.real,
        }
    )
    if _lookup_installed:
        return
    from xarm.x3.report import ReportDataStructure  # noqa: PLC0415

    original = ReportDataStructure.__dict__["create"].__func__

    def create(cls: Any, /, sock_port: int, **kwargs: Any) -> Any:
        return original(cls, _report_port_map.get(sock_port, sock_port), **kwargs)

    ReportDataStructure.create = classmethod(create)
    _lookup_installed = True


def uds_files() -> list[Path]:
    """The ``/tmp/xarmcontroller_uds_*`` files that exist now."""
    return sorted(UDS_DIR.glob(UDS_GLOB))


def assert_no_uds() -> None:
    """Raise when an SDK Unix-socket redirect file exists."""
    found = uds_files()
    if found:
        raise HrcError(
            f"{', '.join(map(str, found))} exists: the xArm SDK would connect there instead "
            "of over TCP; remove it (it belongs to a local xArm controller) before testing"
        )


def current_ports() -> XArmPorts:
    from xarm.core.config.x_config import XCONF  # noqa: PLC0415 - keep the SDK import lazy

    c = XCONF.SocketConf
    return XArmPorts(
        int(c.TCP_CONTROL_PORT),
        int(c.TCP_REPORT_NORM_PORT),
        int(c.TCP_REPORT_RICH_PORT),
        int(c.TCP_REPORT_REAL_PORT),
    )


def point_sdk_at(ports: XArmPorts) -> XArmPorts:
    """Make every later ``XArmAPI`` of this process use ``ports``; return the old ones."""
    ports.check()
    assert_no_uds()
    from xarm.core.config.x_config import XCONF  # noqa: PLC0415

    old = current_ports()
    c = XCONF.SocketConf
    c.TCP_CONTROL_PORT = ports.control
    c.TCP_REPORT_NORM_PORT = ports.normal
    c.TCP_REPORT_RICH_PORT = ports.rich
    c.TCP_REPORT_REAL_PORT = ports.real
    _set_report_lookup(ports)
    return old


@contextmanager
def sdk_pointed_at(ports: XArmPorts) -> Iterator[XArmPorts]:
    """``point_sdk_at`` for a block, restoring the previous ports afterwards."""
    old = point_sdk_at(ports)
    try:
        yield ports
    finally:
        from xarm.core.config.x_config import XCONF  # noqa: PLC0415

        c = XCONF.SocketConf
        c.TCP_CONTROL_PORT = old.control
        c.TCP_REPORT_NORM_PORT = old.normal
        c.TCP_REPORT_RICH_PORT = old.rich
        c.TCP_REPORT_REAL_PORT = old.real
        _set_report_lookup(old)
