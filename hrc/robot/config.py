"""Robot daemon configuration: typed frozen dataclasses loaded from TOML.

Relative paths are taken from the configuration file's folder. Every defect is
one ``ConfigError`` naming the file and the key (``hrc.settings``).
"""

from __future__ import annotations

import dataclasses
import ipaddress
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from hrc.dashboard.config import DashboardConfig
from hrc.errors import ConfigError
from hrc.models import bundled
from hrc.security.config import SecurityConfig, resolve_key_paths
from hrc.settings import load_toml
from hrc.taps.config import TapsConfig
from hrc.wire import DEFAULT_PORT


def _check_host(name: str, host: str) -> None:
    try:
        ipaddress.ip_address(host)
    except ValueError:
        raise ValueError(f"{name}: {host!r} is not an IP address") from None


@dataclass(frozen=True, slots=True)
class RobotNetworkConfig:
    """Where the human daemon is, and where this daemon listens."""

    human_host: str = "127.0.0.1"
    human_port: int = DEFAULT_PORT
    bind_host: str = "127.0.0.1"
    #: 0 = any free port (the human daemon learns it from the subscription).
    bind_port: int = 0
    lease_ms: int = 3000
    #: No accepted FRAME for this long = stale input: no new trigger.
    stale_ms: float = 100.0
    #: Who else may ask `hrc-robot status` (CIDRs; loopback and human_host always may).
    status_allow: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        _check_host("human_host", self.human_host)
        for cidr in self.status_allow:
            try:
                ipaddress.ip_network(cidr, strict=False)
            except ValueError:
                raise ValueError(f"status_allow: {cidr!r} is not a network (CIDR)") from None
        _check_host("bind_host", self.bind_host)
        if not 1 <= self.human_port <= 65535:
            raise ValueError(f"human_port: {self.human_port} is not a UDP port")
        if not 0 <= self.bind_port <= 65535:
            raise ValueError(f"bind_port: {self.bind_port} is not a UDP port")
        if not 100 <= self.lease_ms <= 60_000:
            raise ValueError("lease_ms: must be in [100, 60000]")
        if not (math.isfinite(self.stale_ms) and self.stale_ms > 0):
            raise ValueError("stale_ms: must be positive")


@dataclass(frozen=True, slots=True)
class IntentConfig:
    """The intent model and the decision policy over its probabilities."""

    model: str = ""
    #: "" = the model's own default threshold (its metadata).
    threshold: float | None = None
    min_time_s: float = 0.06
    refractory_s: float = 1.0
    #: "threshold" (DecisionPolicy) or "gep" (GepDecoder: a task grammar decodes).
    decoder: Literal["threshold", "gep"] = "threshold"
    #: gep: the task grammar (.pcfg); "" = the bundled gestures grammar.
    grammar: str = ""
    #: gep: grammar posterior a gesture must reach (and hold for min_time_s).
    commit_prob: float = 0.8
    #: gep: certain rest this long restarts the parse (bounded cost).
    reset_rest_s: float = 1.5
    #: gep: the parse restarts after this many frames even without rest.
    max_frames: int = 4096

    def __post_init__(self) -> None:
        if not self.model:
            raise ValueError("model: the ONNX intent model file is required")
        if self.threshold is not None and not 0 < self.threshold < 1:
            raise ValueError(f"threshold: {self.threshold} is outside (0, 1)")
        if not 0.5 <= self.commit_prob < 1:
            raise ValueError(f"commit_prob: {self.commit_prob} is outside [0.5, 1)")
        if not (math.isfinite(self.reset_rest_s) and self.reset_rest_s >= 0):
            raise ValueError("reset_rest_s: must be finite and >= 0")
        if self.max_frames < 16:
            raise ValueError("max_frames: must be >= 16")


@dataclass(frozen=True, slots=True)
class ExplainConfig:
    """Explanation records of decisions and actions (docs/explanations.md)."""

    #: JSON-lines file the records are appended to; "" = none.
    log: str = ""
    #: "host:port" addresses that get every record as an explanation CONTROL datagram.
    send_to: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for addr in self.send_to:
            host, sep, port = addr.rpartition(":")
            if not sep or not port.isdigit() or not 1 <= int(port) <= 65535:
                raise ValueError(f"send_to: {addr!r} is not HOST:PORT")
            _check_host("send_to", host)

    def addresses(self) -> list[tuple[str, int]]:
        return [(a.rpartition(":")[0], int(a.rpartition(":")[2])) for a in self.send_to]


@dataclass(frozen=True, slots=True)
class ResponsesConfig:
    """What each gesture triggers: a ProMP file (``hrc.robot.promp`` .npz/.promp), or a
    task (a folder with task.json, or ``task:NAME``) planned action by action; "" = none."""

    wave: str = ""
    grab: str = ""

    def paths(self) -> dict[str, str]:
        return {k: v for k, v in (("wave", self.wave), ("grab", self.grab)) if v}


@dataclass(frozen=True, slots=True)
class SimArmConfig:
    """A kinematic xArm 6 in this process tree (no hardware)."""

    kind: Literal["sim"] = "sim"


@dataclass(frozen=True, slots=True)
class XArmConfig:
    """A UFactory xArm (or ``hrc-robot sim-arm``) through xarm-python-sdk."""

    kind: Literal["xarm"] = "xarm"
    host: str = "192.168.1.185"
    #: 0 = the SDK's own port (502 control, 30001/30002/30003 reports).
    control_port: int = 0
    report_port: int = 0
    report_real_port: int = 0
    report_normal_port: int = 0
    gripper: bool = True
    gripper_speed: float = 5000.0
    ready_timeout_s: float = 3.0

    def __post_init__(self) -> None:
        _check_host("host", self.host)
        for name in ("control_port", "report_port", "report_real_port", "report_normal_port"):
            if not 0 <= getattr(self, name) <= 65535:
                raise ValueError(f"{name}: {getattr(self, name)} is not a TCP port")
        if not (math.isfinite(self.ready_timeout_s) and self.ready_timeout_s > 0):
            raise ValueError("ready_timeout_s: must be positive")


ArmConfig = SimArmConfig | XArmConfig


@dataclass(frozen=True, slots=True)
class ServoConfig:
    period_ms: float = 4.0
    #: Ask for SCHED_FIFO and mlockall in the servo process (needs the privileges).
    realtime: bool = False

    def __post_init__(self) -> None:
        if not 1.0 <= self.period_ms <= 100.0:
            raise ValueError("period_ms: must be in [1, 100]")


@dataclass(frozen=True, slots=True)
class RobotConfig:
    intent: IntentConfig
    network: RobotNetworkConfig = field(default_factory=RobotNetworkConfig)
    responses: ResponsesConfig = field(default_factory=ResponsesConfig)
    arm: ArmConfig = field(default_factory=SimArmConfig)
    servo: ServoConfig = field(default_factory=ServoConfig)
    explain: ExplainConfig = field(default_factory=ExplainConfig)
    #: MCAP log, LSL outlets, zenoh bridge (docs/ecosystem.md).
    taps: TapsConfig = field(default_factory=TapsConfig)
    dashboard: DashboardConfig = field(default_factory=DashboardConfig)
    #: Datagram authentication: the MAC key, or insecure mode (docs/security.md).
    security: SecurityConfig = field(default_factory=SecurityConfig)


#: A model path ``bundled:intent.onnx`` names a file shipped with hrc (hrc/models).
BUNDLED = "bundled:"
#: A response ``task:handover`` names a task shipped with hrc (hrc/tasks/handover):
#: a planned sentence of actions instead of one ProMP (docs/planner.md).
TASK = "task:"
TASK_MANIFEST = "task.json"


def _shipped_task(name: str, source: str, key: str) -> Path:
    folder = Path(__file__).resolve().parents[1] / "tasks" / name
    if not name or not (folder / TASK_MANIFEST).is_file():
        raise ConfigError(f"no shipped task {name!r} (hrc/tasks/)", source=source, key=key)
    return folder / TASK_MANIFEST


def load_robot_config(path: str | os.PathLike[str]) -> RobotConfig:
    """Load and check ``path``; model and response files must exist."""
    return resolve_robot_config(load_toml(path, RobotConfig), path)


def resolve_robot_config(
    cfg: RobotConfig, path: str | os.PathLike[str], problems: list[ConfigError] | None = None
) -> RobotConfig:
    """``cfg`` (as read from ``path``) with its paths resolved: relative to the
    file's folder, ``bundled:`` and ``task:`` names to shipped files. A file that
    must exist and does not raises ``ConfigError``; with ``problems``, each is
    appended there instead and its path is left as written (check-config)."""
    base = Path(path).resolve().parent

    def find(key: str, p: str) -> str:
        if p.startswith(BUNDLED):
            try:
                return str(bundled(p[len(BUNDLED) :]))
            except ConfigError as exc:
                raise ConfigError(exc.problem, source=str(path), key=key) from None
        if p.startswith(TASK):
            return str(_shipped_task(p[len(TASK) :], str(path), key))
        q = (base / os.path.expanduser(p)).resolve()
        if q.is_dir() and (q / TASK_MANIFEST).is_file():
            return str(q / TASK_MANIFEST)  # a task folder: a planned response
        if not q.is_file():
            raise ConfigError(f"file {q} does not exist", source=str(path), key=key)
        return str(q)

    def resolve(key: str, p: str) -> str:
        try:
            return find(key, p)
        except ConfigError as exc:
            if problems is None:
                raise
            problems.append(exc)
            return p

    intent = dataclasses.replace(cfg.intent, model=resolve("intent.model", cfg.intent.model))
    if intent.grammar:
        intent = dataclasses.replace(intent, grammar=resolve("intent.grammar", intent.grammar))
    explain = cfg.explain
    if explain.log:
        log_path = (base / os.path.expanduser(explain.log)).resolve()
        explain = dataclasses.replace(explain, log=str(log_path))
    taps = cfg.taps
    if taps.mcap_path:  # written relative to the config file, like the explanation log
        mcap = (base / os.path.expanduser(taps.mcap_path)).resolve()
        taps = dataclasses.replace(taps, mcap_path=str(mcap))
    responses = ResponsesConfig(
        **{k: resolve(f"responses.{k}", v) for k, v in cfg.responses.paths().items()}
    )
    security = resolve_key_paths(cfg.security, base)
    return dataclasses.replace(
        cfg, intent=intent, responses=responses, explain=explain, taps=taps, security=security
    )
