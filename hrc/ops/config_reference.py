"""Generated configuration references: docs/configuration-robot.md.

``reference_markdown(cls, ...)`` renders every key of a config dataclass tree
(``hrc.settings.iter_keys``) as one table per section, with its type, unit,
default and meaning. A meaning comes from, in order: the field's
``metadata["doc"]``, its ``#:`` comment in the class source, or a table here
for keys documented nowhere else. ``python -m hrc.ops.config_reference
--robot`` prints the robot daemon's reference; tests/test_ops_config_reference.py
keeps docs/configuration-robot.md in sync and every key documented.
"""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import re
import sys
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Final

from hrc.robot.config import (
    IntentConfig,
    ResponsesConfig,
    RobotConfig,
    RobotNetworkConfig,
    ServoConfig,
    SimArmConfig,
    XArmConfig,
)
from hrc.settings import KeySpec, iter_keys, toml_value

_UNITS: Final[dict[str, str]] = {"_s": "s", "_ms": "ms", "_hz": "Hz", "_mm": "mm", "_us": "us"}
_FIELD: Final = re.compile(r"([A-Za-z_]\w*)\s*:")


_ATTR_DOCS: dict[type[Any], dict[str, str]] = {}


def attribute_docs(cls: type[Any]) -> dict[str, str]:
    """``#:`` comments written just above each field of ``cls`` (Sphinx style)."""
    if cls in _ATTR_DOCS:
        return _ATTR_DOCS[cls]
    try:
        src = inspect.getsource(cls)
    except (OSError, TypeError):
        return {}
    out: dict[str, str] = _ATTR_DOCS.setdefault(cls, {})
    pending: list[str] = []
    for line in src.splitlines()[1:]:
        s = line.strip()
        if s.startswith("#:"):
            pending.append(s[2:].strip())
            continue
        m = _FIELD.match(s)
        if m and pending:
            out[m.group(1)] = " ".join(pending)
        if s and not s.startswith("#"):
            pending = []
    return out


def key_doc(
    spec: KeySpec, table: Mapping[tuple[type[Any], str], tuple[str, str]]
) -> tuple[str, str]:
    """``(unit, meaning)``; the meaning is ``""`` where none is written down."""
    unit = str(spec.metadata.get("unit", ""))
    meaning = str(spec.metadata.get("doc", "")) or attribute_docs(spec.owner).get(spec.name, "")
    t_unit, t_meaning = table.get((spec.owner, spec.name), ("", ""))
    meaning = meaning or t_meaning
    unit = unit or t_unit
    if not unit:
        unit = next((u for suffix, u in _UNITS.items() if spec.name.endswith(suffix)), "")
    return unit, meaning


def _default_text(spec: KeySpec) -> str:
    if spec.default is dataclasses.MISSING:
        return "required"
    if spec.default is None:
        return '`""` (none)'
    value: Any = list(spec.default) if isinstance(spec.default, tuple) else spec.default
    return f"`{toml_value(value)}`"


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def undocumented(
    cls: type[Any], table: Mapping[tuple[type[Any], str], tuple[str, str]]
) -> list[str]:
    """Keys with no meaning anywhere (the sync test wants none)."""
    return [s.key for s in iter_keys(cls) if not key_doc(s, table)[1]]


def reference_markdown(
    cls: type[Any],
    *,
    title: str,
    intro: Sequence[str],
    sections: Mapping[str, str],
    table: Mapping[tuple[type[Any], str], tuple[str, str]],
) -> str:
    out = [f"# {title}", "", *intro]
    groups: dict[tuple[str, str], list[KeySpec]] = {}
    for spec in iter_keys(cls):
        groups.setdefault((spec.key.rpartition(".")[0], spec.when), []).append(spec)
    seen: set[str] = set()
    for (section, when), specs in sorted(groups.items(), key=lambda g: g[0][0] != ""):
        specs.sort(key=lambda s: s.name != "kind")
        head = f"`[{section}]`" if section else "Top level"
        out += ["", f"## {head}" + (f" — `{when}`" if when else "")]
        if section not in seen:
            seen.add(section)
            if section in sections:
                out += ["", sections[section]]
        out += ["", "| key | type | unit | default | meaning |", "|---|---|---|---|---|"]
        for spec in specs:
            unit, meaning = key_doc(spec, table)
            out.append(
                f"| `{spec.name}` | {spec.type_name} | {unit or '—'} |"
                f" {_default_text(spec)} | {_cell(meaning) or '(undocumented)'} |"
            )
    return "\n".join(out) + "\n"


# -- the robot daemon -------------------------------------------------------------

#: Keys that carry no ``#:`` comment or metadata in hrc/robot/config.py.
ROBOT_DOCS: Final[dict[tuple[type[Any], str], tuple[str, str]]] = {
    (IntentConfig, "model"): (
        "",
        "required: the ONNX intent model (docs/intent.md); `bundled:intent.onnx` is hrc's",
    ),
    (IntentConfig, "min_time_s"): ("", "a gesture must stay above the threshold this long"),
    (IntentConfig, "refractory_s"): ("", "quiet time after a trigger"),
    (RobotNetworkConfig, "human_host"): ("", "IP address of the human daemon (hrc-human)"),
    (RobotNetworkConfig, "human_port"): ("", "its UDP port (its network.bind_port)"),
    (RobotNetworkConfig, "bind_host"): (
        "",
        "IP address this daemon's UDP socket binds; `hrc-robot status` asks here",
    ),
    (RobotNetworkConfig, "lease_ms"): ("", "subscription lease asked for, in [100, 60000]"),
    (ResponsesConfig, "wave"): (
        "",
        'the response to a wave: a ProMP file, a task folder or `task:NAME`; `""`: none',
    ),
    (ResponsesConfig, "grab"): ("", 'the response to a grab (as `wave`); `""`: none'),
    (SimArmConfig, "kind"): ("", "a kinematic xArm 6 inside the servo process (no hardware)"),
    (XArmConfig, "kind"): ("", "a UFactory xArm (or `hrc-robot sim-arm`) through xarm-python-sdk"),
    (XArmConfig, "host"): ("", "the control box's IP address (or the emulator's)"),
    (XArmConfig, "report_port"): ("", "rich report stream port; 0 = the SDK's (30002)"),
    (XArmConfig, "report_real_port"): ("", "real-time report port; 0 = the SDK's (30003)"),
    (XArmConfig, "report_normal_port"): ("", "normal report port; 0 = the SDK's (30001)"),
    (XArmConfig, "gripper"): ("", "use the gripper (RS485 pass-through)"),
    (XArmConfig, "gripper_speed"): ("r/min", "gripper speed (the SDK's unit)"),
    (XArmConfig, "ready_timeout_s"): (
        "",
        "how long to wait for the report stream to show servo mode at connect",
    ),
    (ServoConfig, "period_ms"): ("", "servo period, in [1, 100]; 4 ms = 250 Hz"),
}

ROBOT_SECTIONS: Final[dict[str, str]] = {
    "network": "Where the human daemon is, and where this daemon listens.",
    "intent": "The intent model and the decision over its probabilities.",
    "responses": "What each gesture triggers.",
    "arm": "The arm the servo process drives; `kind` picks one of the tables below.",
    "servo": "The servo process (docs/servo.md).",
    "explain": "Explanation records of decisions and actions.",
    "taps": "Copies of the data for other tools (MCAP, LSL, zenoh).",
    "dashboard": "The browser dashboard.",
    "security": "Datagram authentication: the MAC key, or insecure mode (docs/security.md).",
}

ROBOT_INTRO: Final[tuple[str, ...]] = (
    "<!-- Generated by `python -m hrc.ops.config_reference --robot`; edit the",
    "     dataclasses in hrc/robot/config.py (a `#:` comment above a field is its",
    "     meaning) or hrc/ops/config_reference.py. tests/test_ops_config_reference.py",
    "     checks that this file is in sync and that every key is documented. -->",
    "",
    "`hrc-robot run --config daemons/robot.toml` reads one TOML file;",
    "`hrc-robot check-config --config FILE` checks it (and opens its model files)",
    "and prints the effective configuration. `daemons/robot.toml` is the shipped",
    "default (a real xArm, the glove PC on the LAN) and `daemons/robot-sim.toml`",
    "everything on one machine against `hrc-robot sim-arm`.",
    "",
    "Rules that hold for every key:",
    "",
    "* An absent key takes its default; an absent section takes all its defaults.",
    "  Unknown keys are errors (with a did-you-mean).",
    '* TOML has no null: for an optional key, `""` means *none*.',
    "* Numbers must be finite; an integer is accepted where a number is expected.",
    "* Relative paths are relative to the directory of the config file;",
    "  `bundled:NAME` is a model shipped with hrc (hrc/models). Model, ProMP and",
    "  grammar files must exist.",
    "* Every error names the file and the dotted key, e.g.",
    "  `daemons/robot.toml: intent.threshold: 1.5 is outside (0, 1)`.",
)


def robot_reference() -> str:
    """docs/configuration-robot.md."""
    return reference_markdown(
        RobotConfig,
        title="hrc-robot configuration reference",
        intro=ROBOT_INTRO,
        sections=ROBOT_SECTIONS,
        table=ROBOT_DOCS,
    )


def main(argv: Sequence[str] | None = None, out: Callable[[str], Any] = sys.stdout.write) -> int:
    p = argparse.ArgumentParser(prog="python -m hrc.ops.config_reference", description=__doc__)
    p.add_argument("--robot", action="store_true", required=True, help="the robot daemon's")
    p.parse_args(argv)
    out(robot_reference())
    return 0


__all__ = [
    "ROBOT_DOCS",
    "attribute_docs",
    "key_doc",
    "main",
    "reference_markdown",
    "robot_reference",
    "undocumented",
]

if __name__ == "__main__":
    raise SystemExit(main())
