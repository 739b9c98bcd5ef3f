"""The human daemon's configuration (``daemons/human.toml``), typed and checked at load.

``load_human_config(path)`` reads the TOML file into ``HumanConfig`` with
``hrc.settings`` (unknown keys, wrong types and impossible values are one
``ConfigError`` naming the file and the dotted key), then resolves paths:
relative paths are relative to the config file's directory, so the daemon does
not depend on its working directory; a file that must be read (a replay's
capture) must exist, and a file to be written (a capture to record) must have
an existing directory. ``dump_table`` rewrites the ``[table]`` section in place
for ``hrc-human calibrate``; ``describe`` is ``hrc-human check-config``'s
output; ``python -m hrc.human.config --markdown`` prints the key reference
(docs/configuration-human.md).
"""

from __future__ import annotations

import argparse
import dataclasses
import ipaddress
import os
import re
import sys
import tempfile
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final, Literal

from hrc.dashboard.config import DashboardConfig
from hrc.errors import ConfigError
from hrc.glove.config import BleLinkConfig, GloveSourceConfig, ReplayConfig, SerialLinkConfig
from hrc.glove.message import NOMINAL_PERIOD_S
from hrc.human.sensors import BleSensorConfig
from hrc.human.subscriptions import parse_allowlist
from hrc.mocap.config import (
    MocapConfig,
    NoMocapConfig,
    OcclusionConfig,
    ReplayMocapConfig,
    SimMocapConfig,
    ViconMocapConfig,
)
from hrc.mocap.table import TableFrame
from hrc.security.config import SecurityConfig, resolve_key_paths
from hrc.settings import KeySpec, dumps_toml, iter_keys, kind_of, load_toml, to_mapping, toml_value
from hrc.taps.config import TapsConfig
from hrc.wire import DEFAULT_PORT

MAX_LEASE_S: Final[float] = 60.0
MAX_SUBSCRIBERS: Final[int] = 256
# A doubled 6-byte message takes 1.04 ms at 115200 baud; the emulator needs more than that.
MIN_SIM_PERIOD_S: Final[float] = 0.002


@dataclass(frozen=True, slots=True)
class NetworkConfig:
    """The UDP socket and who may subscribe (SPEC.md section 6)."""

    bind_host: str = "127.0.0.1"
    bind_port: int = DEFAULT_PORT
    allow: tuple[str, ...] = ("127.0.0.1/32",)
    lease_s: float = 3.0
    max_subscribers: int = 8

    def __post_init__(self) -> None:
        try:
            host = ipaddress.ip_address(self.bind_host)
        except ValueError:
            raise ValueError(
                f"bind_host must be an IP address such as 127.0.0.1, 0.0.0.0 or ::,"
                f" got {self.bind_host!r}"
            ) from None
        if not 1 <= self.bind_port <= 65535:
            raise ValueError(f"bind_port must be in 1..65535, got {self.bind_port}")
        if not self.allow:
            raise ValueError("allow must list at least one address or network")
        try:
            nets = parse_allowlist(self.allow)
        except ValueError as exc:
            raise ValueError(f"allow entry {exc}") from None
        # A v6 wildcard socket also receives IPv4 peers (as IPv4-mapped addresses).
        if not (host.version == 6 and host.is_unspecified) and not any(
            n.version == host.version for n in nets
        ):
            raise ValueError(
                f"allow has no IPv{host.version} network, so no peer can reach"
                f" bind_host {self.bind_host}"
            )
        if not 0 < self.lease_s <= MAX_LEASE_S:
            raise ValueError(f"lease_s must be in (0, {MAX_LEASE_S:g}] seconds, got {self.lease_s}")
        if not 1 <= self.max_subscribers <= MAX_SUBSCRIBERS:
            raise ValueError(
                f"max_subscribers must be in 1..{MAX_SUBSCRIBERS}, got {self.max_subscribers}"
            )


@dataclass(frozen=True, slots=True)
class SimGloveConfig:
    """An emulated glove on a pty, playing the simulated hand's gestures (no hardware)."""

    kind: Literal["sim"] = "sim"
    seed: int = 0
    byte_loss: float = 0.0
    bit_flip: float = 0.0
    stall_rate_hz: float = 0.0
    period_s: float = NOMINAL_PERIOD_S

    def __post_init__(self) -> None:
        for name in ("byte_loss", "bit_flip"):
            p = getattr(self, name)
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"{name} must be a probability in [0, 1], got {p}")
        if not 0.0 <= self.stall_rate_hz <= 1000.0:
            raise ValueError(f"stall_rate_hz must be in [0, 1000], got {self.stall_rate_hz}")
        if not MIN_SIM_PERIOD_S <= self.period_s <= 1.0:
            raise ValueError(
                f"period_s must be in [{MIN_SIM_PERIOD_S}, 1] seconds, got {self.period_s}"
            )


@dataclass(frozen=True, slots=True)
class CaptureConfig:
    """Record the session (glove reads, mocap frames, datagrams) as one pcapng file."""

    path: str | None = None


@dataclass(frozen=True, slots=True)
class StatusConfig:
    """How often the daemon refreshes its status summary."""

    interval_s: float = 1.0

    def __post_init__(self) -> None:
        if not 0.05 <= self.interval_s <= 3600.0:
            raise ValueError(f"interval_s must be in [0.05, 3600] seconds, got {self.interval_s}")


GloveConfig = GloveSourceConfig | SimGloveConfig


@dataclass(frozen=True, slots=True, kw_only=True)
class HumanConfig:
    """Everything ``hrc-human run`` needs (``daemons/human.toml``)."""

    network: NetworkConfig = field(default_factory=NetworkConfig)
    glove: GloveConfig
    mocap: MocapConfig
    occlusion: OcclusionConfig = field(default_factory=OcclusionConfig)
    table: TableFrame | None = None
    mocap_stale_ms: float = 100.0
    capture: CaptureConfig = field(default_factory=CaptureConfig)
    status: StatusConfig = field(default_factory=StatusConfig)
    taps: TapsConfig = field(default_factory=TapsConfig)
    dashboard: DashboardConfig = field(default_factory=DashboardConfig)
    sensors: tuple[BleSensorConfig, ...] = ()
    security: SecurityConfig = field(default_factory=SecurityConfig)

    def __post_init__(self) -> None:
        ids = [s.id for s in self.sensors]
        if len(set(ids)) != len(ids):
            raise ValueError(f"sensors: each [[sensors]] needs its own id, got {ids}")
        if not 0 < self.mocap_stale_ms <= 10_000:
            raise ValueError(
                f"mocap_stale_ms must be in (0, 10000] milliseconds, got {self.mocap_stale_ms}"
            )
        if (
            isinstance(self.mocap, ViconMocapConfig)
            and not self.mocap.table_subject
            and self.table is None
        ):
            raise ValueError(
                "table is required when mocap.table_subject is empty (no table markers"
                " to read): run hrc-human calibrate, or name the table subject"
            )


# -- loading -------------------------------------------------------------------


def load_human_config(path: str | os.PathLike[str]) -> HumanConfig:
    """Read, check and resolve ``path``; every defect raises ``ConfigError``."""
    return resolve_human_config(load_toml(path, HumanConfig), path)


def resolve_human_config(
    config: HumanConfig, path: str | os.PathLike[str], problems: list[ConfigError] | None = None
) -> HumanConfig:
    """``config`` (as read from ``path``) with absolute, checked paths. A bad path
    raises ``ConfigError``; with ``problems``, each is appended there instead and
    its path is left as written (check-config reports them all)."""
    base = Path(path).resolve().parent
    resolved = _resolve_paths(config, "", base, str(path), problems)
    assert isinstance(resolved, HumanConfig)
    # Key files, like every path, are relative to the config file's folder.
    return dataclasses.replace(resolved, security=resolve_key_paths(resolved.security, base))


def _is_path_field(name: str) -> bool:
    return name == "path" or name.endswith("_path")


def path_fields(obj: Any, key: str = "") -> list[tuple[str, str, bool]]:
    """``(dotted key, path, reads)`` of every path set in ``obj``: ``reads`` for a
    replay's capture, else a file the daemon writes."""
    if not dataclasses.is_dataclass(obj) or isinstance(obj, type):
        return []
    out: list[tuple[str, str, bool]] = []
    for f in dataclasses.fields(obj):
        if not f.init:
            continue
        value = getattr(obj, f.name)
        fkey = f"{key}.{f.name}" if key else f.name
        if _is_path_field(f.name) and isinstance(value, str) and value:
            out.append((fkey, value, kind_of(type(obj)) == "replay"))
        elif dataclasses.is_dataclass(value):
            out.extend(path_fields(value, fkey))
    return out


def _resolve_paths(
    obj: Any, key: str, base: Path, source: str, problems: list[ConfigError] | None = None
) -> Any:
    """A copy of ``obj`` with absolute paths, checked: inputs exist, outputs can be made."""
    if not dataclasses.is_dataclass(obj) or isinstance(obj, type):
        return obj
    changes: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        if not f.init:
            continue
        value = getattr(obj, f.name)
        fkey = f"{key}.{f.name}" if key else f.name
        if _is_path_field(f.name) and isinstance(value, str):
            # A replay reads its capture; everything else writes its file.
            reads = kind_of(type(obj)) == "replay"
            try:
                changes[f.name] = _check_path(value, reads, base, source, fkey)
            except ConfigError as exc:
                if problems is None:
                    raise
                problems.append(exc)
        elif dataclasses.is_dataclass(value):
            new = _resolve_paths(value, fkey, base, source, problems)
            if new is not value:
                changes[f.name] = new
    return dataclasses.replace(obj, **changes) if changes else obj


def _check_path(value: str, reads: bool, base: Path, source: str, key: str) -> str:
    # os.path's expanduser leaves ~nosuchuser as it is; Path's raises RuntimeError.
    p = Path(os.path.expanduser(value))
    if not p.is_absolute():
        p = base / p
    if reads:
        if not p.is_file():
            what = "is not a file" if p.exists() else "does not exist"
            raise ConfigError(f"{p} {what}", source=source, key=key)
    else:
        if p.is_dir():
            raise ConfigError(f"{p} is a directory, not a file to write", source=source, key=key)
        if not p.parent.is_dir():
            raise ConfigError(f"directory {p.parent} does not exist", source=source, key=key)
    return str(p)


# -- check-config --------------------------------------------------------------


def describe(config: HumanConfig) -> str:
    """The effective configuration as TOML (defaults filled in, paths resolved)."""
    head = "# effective hrc-human configuration: defaults filled in, paths resolved\n"
    text = dumps_toml(to_mapping(config))
    if config.table is None:
        text += "\n# [table]: not set (the mocap source's table markers define the frame)\n"
    return head + text


# -- calibrate: rewrite [table] in place ---------------------------------------

_HEADER_RE: Final = re.compile(r"^\s*\[\[?\s*([^\[\]#]+?)\s*\]\]?\s*(?:#.*)?$")


def _header_name(raw: str) -> str:
    parts = [p.strip().strip("\"'") for p in raw.split(".")]
    return ".".join(parts)


def _advance(line: str, state: str | None, depth: int) -> tuple[str | None, int]:
    """Lexer state after ``line``: inside which multi-line string, and array/table depth."""
    i, n = 0, len(line)
    while i < n:
        if state is not None:
            if state == '"""' and line[i] == "\\":
                i += 2
                continue
            if line.startswith(state, i):
                state = None
                i += 3
            else:
                i += 1
            continue
        c = line[i]
        if c == "#":
            break
        if line.startswith(('"""', "'''"), i):
            state = line[i : i + 3]
            i += 3
            continue
        if c in "\"'":
            i += 1
            while i < n and line[i] != c:
                i += 2 if c == '"' and line[i] == "\\" else 1
        elif c in "[{":
            depth += 1
        elif c in "]}":
            depth = max(0, depth - 1)
        i += 1
    return state, depth


def _table_span(lines: Sequence[str]) -> tuple[int, int] | None:
    """Lines ``[start, end)`` of the ``[table]`` section (and its sub-tables), if any."""
    state: str | None = None
    depth = 0
    start: int | None = None
    for i, line in enumerate(lines):
        if state is None and depth == 0:
            m = _HEADER_RE.match(line)
            if m:
                name = _header_name(m.group(1))
                in_table = name == "table" or name.startswith("table.")
                if start is None and name == "table":
                    start = i
                elif start is not None and not in_table:
                    return start, _trim_tail(lines, start, i)
        state, depth = _advance(line, state, depth)
    return None if start is None else (start, _trim_tail(lines, start, len(lines)))


def _trim_tail(lines: Sequence[str], start: int, end: int) -> int:
    # Comments and blank lines just before the next header introduce that header.
    while end > start + 1 and lines[end - 1].strip()[:1] in ("", "#"):
        end -= 1
    return end


def dump_table(path: str | os.PathLike[str], table: TableFrame) -> None:
    """Write ``table`` as the ``[table]`` section of the config file ``path``.

    The section is replaced where it is (or appended); every other line,
    comments included, stays as it was. The result is checked to parse with
    exactly the new table before it atomically replaces the file.
    """
    p = Path(path)
    source = str(p)
    try:
        old = p.read_bytes().decode("utf-8")
        before = tomllib.loads(old)
    except OSError as exc:
        raise ConfigError(f"cannot read: {exc.strerror or exc}", source=source) from None
    except (UnicodeDecodeError, tomllib.TOMLDecodeError, RecursionError) as exc:
        # RecursionError: values nested hundreds deep (tomllib recurses per level).
        raise ConfigError(f"not valid TOML, not rewriting it: {exc}", source=source) from None
    newline = "\r\n" if "\r\n" in old else "\n"
    section = table.to_toml().replace("\n", newline)
    lines = old.splitlines(keepends=True)
    span = _table_span(lines)
    if span is None:
        tail = "" if not old or old.endswith(("\n", "\r")) else newline
        new = old + tail + newline + "# written by hrc-human calibrate" + newline + section
    else:
        start, end = span
        new = "".join(lines[:start]) + section + "".join(lines[end:])
    try:
        after = tomllib.loads(new)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(
            f"table is defined in a form this tool cannot rewrite (use a [table] section): {exc}",
            source=source,
            key="table",
        ) from None
    expected = {k: v for k, v in before.items() if k != "table"}
    expected["table"] = table.to_toml_dict()
    if after != expected:
        raise ConfigError(
            "table is defined in a form this tool cannot rewrite (use a [table] section)",
            source=source,
            key="table",
        )
    _atomic_write(p, new.encode("utf-8"))


def _atomic_write(path: Path, data: bytes) -> None:
    # A crash mid-write must not leave a half-written daemon config.
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, path.stat().st_mode & 0o7777)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


# -- the key reference (docs/configuration-human.md) ---------------------------

_UNITS: Final[dict[str, str]] = {"_s": "s", "_ms": "ms", "_hz": "Hz", "_mm": "mm"}

#: (class, field) -> (unit, meaning); an empty unit is taken from the name's suffix.
_DOCS: Final[dict[tuple[type[Any], str], tuple[str, str]]] = {
    (HumanConfig, "mocap_stale_ms"): (
        "",
        "a FRAME whose newest mocap sample is older than this carries MOCAP_STALE",
    ),
    (NetworkConfig, "bind_host"): (
        "",
        "IP address the UDP socket binds (`0.0.0.0` / `::` for every interface)",
    ),
    (NetworkConfig, "bind_port"): ("", "UDP port: CONTROL in, FRAMEs and replies out (1..65535)"),
    (NetworkConfig, "allow"): (
        "",
        "IP addresses or CIDR networks that may subscribe; others get no answer",
    ),
    (NetworkConfig, "lease_s"): (
        "",
        "longest lease granted, in (0, 60]; robots renew before it ends",
    ),
    (NetworkConfig, "max_subscribers"): (
        "",
        "most robots subscribed at once (1..256); one more is refused with a zero-lease hello",
    ),
    (SerialLinkConfig, "kind"): ("", "the glove over a serial port (HC-05 rfcomm, USB, a pty)"),
    (SerialLinkConfig, "port"): ("", "serial device, e.g. `/dev/hrc-glove` (udev link) or `COM5`"),
    (SerialLinkConfig, "baudrate"): ("baud", "serial speed; the thesis firmware uses 115200"),
    (SerialLinkConfig, "backoff_initial_s"): ("", "first reconnection delay after a lost port"),
    (SerialLinkConfig, "backoff_max_s"): ("", "reconnection delay cap (delays double up to it)"),
    (SerialLinkConfig, "give_up_after_s"): (
        "",
        'stop the daemon once the port was unusable this long; `""`: retry forever',
    ),
    (SerialLinkConfig, "capture_path"): (
        "",
        'also record every serial read as a pcap (link type 147); `""`: none',
    ),
    (BleLinkConfig, "kind"): ("", "the RP2040 glove over BLE notifications"),
    (BleLinkConfig, "service_uuid"): ("", "GATT service UUID of the glove"),
    (BleLinkConfig, "characteristic_uuid"): ("", "GATT characteristic that notifies messages"),
    (BleLinkConfig, "address"): ("", 'device address; give this or `name`, `""` for none'),
    (BleLinkConfig, "name"): ("", 'advertised device name; give this or `address`, `""` for none'),
    (BleLinkConfig, "duplicated"): ("", "each notification holds the doubled 12 bytes (else 6)"),
    (BleLinkConfig, "scan_timeout_s"): ("", "how long to scan for the device"),
    (BleLinkConfig, "connect_timeout_s"): ("", "how long a connection attempt may take"),
    (BleLinkConfig, "backoff_initial_s"): ("", "first reconnection delay"),
    (BleLinkConfig, "backoff_max_s"): ("", "reconnection delay cap"),
    (BleLinkConfig, "give_up_after_s"): ("", 'stop after this long disconnected; `""`: never'),
    (ReplayConfig, "kind"): ("", "glove reads of a recorded capture (pcap/pcapng, link type 147)"),
    (ReplayConfig, "capture_path"): ("", "the capture to replay; must exist"),
    (ReplayConfig, "realtime"): ("", "replay at recorded timing (false: as fast as possible)"),
    (ReplayConfig, "speed"): ("×", "time-lapse factor of a realtime replay (> 0)"),
    (SimGloveConfig, "kind"): (
        "",
        "an emulated glove on a pty playing the simulated hand's gestures",
    ),
    (SimGloveConfig, "seed"): ("", "seed of the gesture schedule and of the injected faults"),
    (SimGloveConfig, "byte_loss"): ("probability", "chance that each byte is dropped, in [0, 1]"),
    (SimGloveConfig, "bit_flip"): ("probability", "chance that each byte has a bit flipped"),
    (SimGloveConfig, "stall_rate_hz"): ("", "mean rate of link stalls (Poisson), 0: none"),
    (SimGloveConfig, "period_s"): ("", "message period (thesis firmware: 0.0115 s, ~87 Hz)"),
    (SimMocapConfig, "kind"): ("", "a synthetic hand (stand / wave / grab, noise, occlusions)"),
    (SimMocapConfig, "seed"): ("", "seed of the synthetic hand"),
    (SimMocapConfig, "rate_hz"): ("", "mocap frame rate"),
    (SimMocapConfig, "noise_mm"): ("", "standard deviation of each coordinate's sensor noise"),
    (SimMocapConfig, "occlusion_rate_hz"): ("", "mean rate at which each marker is occluded"),
    (SimMocapConfig, "occlusion_s"): ("s", "[min, max] duration of an occlusion (uniform)"),
    (ViconMocapConfig, "kind"): ("", "a Vicon system over the DataStream SDK (`vicon_dssdk`)"),
    (ViconMocapConfig, "host"): ("", "DataStream server as `host:port` (TCP, default port 801)"),
    (ViconMocapConfig, "subject"): ("", "the glove's Vicon subject"),
    (ViconMocapConfig, "markers"): ("", "the subject's fingertip markers, thumb..pinky (5 names)"),
    (ViconMocapConfig, "table_subject"): (
        "",
        'subject of the table\'s corner markers; `""`: none, then `[table]` is required',
    ),
    (ViconMocapConfig, "table_markers"): ("", "the 4 corner markers, in order around the table"),
    (ViconMocapConfig, "stream_mode"): ("", "DataStream mode: push, pull, or pull with prefetch"),
    (ViconMocapConfig, "buffer_size"): ("frames", "SDK frame buffer length (>= 1)"),
    (ViconMocapConfig, "up_axis"): ("", "the world's up direction in the Vicon calibration"),
    (ViconMocapConfig, "backoff_initial_s"): ("", "first reconnection delay"),
    (ViconMocapConfig, "backoff_max_s"): ("", "reconnection delay cap"),
    (ReplayMocapConfig, "kind"): ("", "mocap records (link type 148) of a recorded capture"),
    (ReplayMocapConfig, "capture_path"): ("", "the capture to replay; must exist"),
    (ReplayMocapConfig, "realtime"): ("", "replay at recorded timing (false: as fast as possible)"),
    (ReplayMocapConfig, "speed"): ("×", "time-lapse factor of a realtime replay (> 0)"),
    (ReplayMocapConfig, "refill"): (
        "",
        "rebuild samples from the recorded raw observations with the current table and filler",
    ),
    (NoMocapConfig, "kind"): ("", "no motion capture: FRAMEs carry MOCAP_NONE"),
    (OcclusionConfig, "horizon_s"): ("", "how long an unseen marker is extrapolated before LOST"),
    (OcclusionConfig, "window_s"): ("", "time span of the velocity fit used to extrapolate"),
    (OcclusionConfig, "damping_s"): ("", 'decay time constant of that velocity; `""`: constant'),
    (TableFrame, "origin_mm"): ("", "table origin in mocap world coordinates (x, y, z)"),
    (TableFrame, "rotation"): (
        "",
        "3 rows: the table's x, y, z axes in world coordinates (orthonormal, right-handed)",
    ),
    (CaptureConfig, "path"): (
        "",
        'record the session (glove, mocap, datagrams) to this pcapng; `""`: no capture',
    ),
    (StatusConfig, "interval_s"): ("", "how often the status summary is refreshed"),
    (HumanConfig, "sensors"): (
        "",
        (
            "`[[sensors]]` tables: generic BLE sensors streamed as extra channels (keys: `id`,"
            " `address` or `name`, `service`, `characteristic`, `format`, `values`, `units`,"
            " `rate_hz`, `scan_timeout_s`, `backoff_*_s`; docs/dashboard.md)"
        ),
    ),
}

_SECTION_INTRO: Final[dict[str, str]] = {
    "": "Top-level keys, written before the first `[section]`.",
    "network": "The UDP socket and who may subscribe (protocol/SPEC.md section 6).",
    "glove": "The glove source; `kind` picks one of the tables below.",
    "mocap": "The motion-capture source; `kind` picks one of the tables below.",
    "occlusion": "How occluded markers are filled (docs/mocap.md).",
    "table": (
        "The table frame, written by `hrc-human calibrate`; required when the Vicon"
        ' source reads no table markers (`mocap.table_subject = ""`).'
    ),
    "capture": "Recording the session as one pcapng file (docs/captures.md).",
    "status": "The status summary.",
    "dashboard": "The live dashboard in a browser (docs/dashboard.md); off unless enabled.",
    "taps": "Also publish to the lab's tools: MCAP log, LSL outlets, zenoh (docs/ecosystem.md).",
    "security": (
        "Datagram authentication (docs/security.md): a pre-shared MAC key, or an explicit,"
        " loudly logged insecure mode. `hrc-human run` refuses to start with neither."
    ),
}


def key_doc(spec: KeySpec) -> tuple[str, str]:
    """``(unit, meaning)`` of a key; the meaning is ``""`` where none is written down."""
    unit, meaning = spec.metadata.get("unit", ""), spec.metadata.get("doc", "")
    if not meaning:
        unit, meaning = _DOCS.get((spec.owner, spec.name), ("", ""))
    if not unit:
        unit = next((u for suffix, u in _UNITS.items() if spec.name.endswith(suffix)), "")
    return unit, meaning


def _default_text(spec: KeySpec) -> str:
    if spec.default is dataclasses.MISSING:
        return "required"
    if spec.default is None:
        return '`""` (none)'
    value: Any = spec.default
    if isinstance(value, tuple):
        value = list(value)
    return f"`{toml_value(value)}`"


def reference_markdown() -> str:
    """docs/configuration-human.md: every key with its type, unit, default and meaning."""
    out = [
        "# hrc-human configuration reference",
        "",
        "<!-- Generated by `python -m hrc.human.config --markdown`; edit the",
        "     dataclasses in hrc/human/config.py instead. tests/test_human_config.py",
        "     checks that this file is in sync. -->",
        "",
        "`hrc-human run --config daemons/human.toml` reads one TOML file;",
        "`hrc-human check-config --config FILE` checks it and prints the effective",
        "configuration. `daemons/human.toml` is the shipped default (real glove and",
        "Vicon, local only) and `daemons/human-sim.toml` the simulated setup.",
        "",
        "Rules that hold for every key:",
        "",
        "* An absent key takes its default; an absent section takes all its defaults.",
        "  Unknown keys are errors (a typo never goes unnoticed).",
        '* TOML has no null: for an optional key, `""` means *none*.',
        "* Numbers must be finite; an integer is accepted where a number is expected,",
        "  `true`/`false` never are.",
        "* Relative paths are relative to the directory of the config file; `~` is",
        "  expanded. A capture to replay must exist; the directory of a capture to",
        "  record must exist.",
        "* Every error names the file and the dotted key, e.g.",
        "  `daemons/human.toml: network.bind_port: must be in 1..65535, got 0`.",
    ]
    groups: dict[tuple[str, str], list[KeySpec]] = {}
    for spec in iter_keys(HumanConfig):
        section = spec.key.rpartition(".")[0]
        groups.setdefault((section, spec.when), []).append(spec)
    seen: set[str] = set()
    # Top-level keys first (TOML needs them before any section), "kind" first in each table.
    for (section, when), specs in sorted(groups.items(), key=lambda g: g[0][0] != ""):
        specs.sort(key=lambda s: s.name != "kind")
        title = f"`[{section}]`" if section else "Top level"
        out += ["", f"## {title}" + (f" — `{when}`" if when else "")]
        if section not in seen:
            seen.add(section)
            intro = _SECTION_INTRO.get(section)
            if intro:
                out += ["", intro]
        out += ["", "| key | type | unit | default | meaning |", "|---|---|---|---|---|"]
        for spec in specs:
            unit, meaning = key_doc(spec)
            meaning = meaning or "(undocumented)"
            out.append(
                f"| `{spec.name}` | {spec.type_name} | {unit or '—'} |"
                f" {_default_text(spec)} | {meaning} |"
            )
    return "\n".join(out) + "\n"


def main(argv: Sequence[str] | None = None, out: Callable[[str], Any] = sys.stdout.write) -> int:
    """``python -m hrc.human.config --markdown`` (or ``--check FILE``)."""
    p = argparse.ArgumentParser(prog="python -m hrc.human.config", description=__doc__)
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--markdown", action="store_true", help="print the key reference")
    g.add_argument("--check", metavar="FILE", help="load FILE and print the effective config")
    args = p.parse_args(argv)
    if args.markdown:
        out(reference_markdown())
        return 0
    try:
        out(describe(load_human_config(args.check)))
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


__all__ = [
    "CaptureConfig",
    "GloveConfig",
    "HumanConfig",
    "NetworkConfig",
    "SimGloveConfig",
    "StatusConfig",
    "describe",
    "dump_table",
    "key_doc",
    "load_human_config",
    "main",
    "reference_markdown",
]

if __name__ == "__main__":
    raise SystemExit(main())
