"""Configuration of the glove's sources (serial, BLE, replay) and of its emulator.

Each source's config carries a ``kind`` literal, so a ``GloveSourceConfig`` is a
tagged union that ``hrc.glove.source.open_glove_source`` dispatches on, and a
config file or command line only has to say which kind it wants.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from hrc.glove.message import BAUD, NOMINAL_PERIOD_S


def _check_backoff(initial_s: float, max_s: float, give_up_after_s: float | None) -> None:
    if not (0 < initial_s <= max_s and math.isfinite(max_s)):
        raise ValueError(
            f"backoff needs 0 < initial <= max < inf, got initial={initial_s} max={max_s}"
        )
    if give_up_after_s is not None and not give_up_after_s > 0:
        raise ValueError(f"give_up_after_s must be positive or None, got {give_up_after_s}")


def _check_probability(name: str, p: float) -> None:
    if not 0.0 <= p <= 1.0:
        raise ValueError(f"{name} must be a probability in [0, 1], got {p}")


@dataclass(frozen=True, slots=True)
class SerialLinkConfig:
    """The thesis glove over a serial port (HC-05 SPP, USB adapter or a pty).

    Reconnection retries start after ``backoff_initial_s`` and double up to
    ``backoff_max_s``: with the 1 s cap a replugged device streams again within
    about a second. With ``give_up_after_s``, ``run()`` raises ``TransportError``
    once the port has been unusable that long (default: retry forever).
    ``capture_path`` (optional) records every read as a pcap record of link
    type 147 (docs/captures.md).
    """

    port: str
    kind: Literal["serial"] = "serial"
    baudrate: int = BAUD
    backoff_initial_s: float = 0.05
    backoff_max_s: float = 1.0
    give_up_after_s: float | None = None
    capture_path: str | None = None

    def __post_init__(self) -> None:
        if not self.port:
            raise ValueError("serial port must not be empty")
        if self.baudrate <= 0:
            raise ValueError(f"baudrate must be positive, got {self.baudrate}")
        _check_backoff(self.backoff_initial_s, self.backoff_max_s, self.give_up_after_s)


@dataclass(frozen=True, slots=True)
class BleLinkConfig:
    """The RP2040 glove variant over BLE notifications.

    Give exactly one of ``address`` and ``name``. Each notification carries one
    message: 12 bytes (doubled, as the serial firmware sends it) when
    ``duplicated``, else 6. Backoff and ``give_up_after_s`` as for serial.
    """

    service_uuid: str
    characteristic_uuid: str
    address: str | None = None
    name: str | None = None
    kind: Literal["ble"] = "ble"
    duplicated: bool = True
    scan_timeout_s: float = 10.0
    connect_timeout_s: float = 10.0
    backoff_initial_s: float = 0.25
    backoff_max_s: float = 2.0
    give_up_after_s: float | None = None

    def __post_init__(self) -> None:
        if (self.address is None) == (self.name is None):
            raise ValueError("give exactly one of address and name")
        if not (self.service_uuid and self.characteristic_uuid):
            raise ValueError("service_uuid and characteristic_uuid must not be empty")
        if self.scan_timeout_s <= 0 or self.connect_timeout_s <= 0:
            raise ValueError("scan and connect timeouts must be positive")
        _check_backoff(self.backoff_initial_s, self.backoff_max_s, self.give_up_after_s)


@dataclass(frozen=True, slots=True)
class ReplayConfig:
    """A recorded glove capture (pcap or pcapng, link type 147) fed to the framer.

    ``realtime=False`` replays as fast as possible; otherwise at recorded
    timing, ``speed`` times faster.
    """

    capture_path: str
    kind: Literal["replay"] = "replay"
    realtime: bool = True
    speed: float = 1.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.speed) and self.speed > 0):
            raise ValueError(f"speed must be a positive finite number, got {self.speed}")


GloveSourceConfig = SerialLinkConfig | BleLinkConfig | ReplayConfig


@dataclass(frozen=True, slots=True)
class GloveEmulatorConfig:
    """What ``hrc.glove.emulator.serve`` runs.

    ``script`` is a text script (``hrc.glove.script`` describes the format) and
    ``capture`` a recorded glove capture to replay; with neither, a seeded
    ``grab_release`` script plays. ``stall_s`` is the (min, max) duration of a
    stall, drawn uniformly; ``wait_for_start=False`` streams without waiting
    for the host's ``b"1"`` (a glove that was started by an earlier session).
    """

    period_s: float = NOMINAL_PERIOD_S
    jitter_s: float = 0.0003
    script: str | None = None
    capture: str | None = None
    loop: bool = True
    byte_loss: float = 0.0
    bit_flip: float = 0.0
    stall_rate_hz: float = 0.0
    stall_s: tuple[float, float] = (0.02, 0.06)
    seed: int = 0
    link_path: str | None = None
    wait_for_start: bool = True
    #: Bursts of random bytes between messages, per second (a noisy line).
    garbage_rate_hz: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.period_s) and self.period_s > 0):
            raise ValueError(f"period_s must be positive, got {self.period_s}")
        if not 0 <= self.jitter_s < self.period_s / 2:
            raise ValueError(f"jitter_s must be in [0, period_s/2), got {self.jitter_s}")
        if self.script is not None and self.capture is not None:
            raise ValueError("give a script or a capture, not both")
        _check_probability("byte_loss", self.byte_loss)
        _check_probability("bit_flip", self.bit_flip)
        if self.stall_rate_hz < 0 or self.garbage_rate_hz < 0:
            raise ValueError("stall_rate_hz and garbage_rate_hz must be >= 0")
        lo, hi = self.stall_s
        if not 0 <= lo <= hi:
            raise ValueError(f"stall_s must be (min, max) with 0 <= min <= max, got {self.stall_s}")
