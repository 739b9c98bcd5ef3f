"""A planner task on disk: an action grammar, one ProMP per action terminal, an optional
haptic model, tied together by ``task.json`` (docs/planner.md).

::

    {"format": "hrc.task", "version": 1, "name": "handover",
     "grammar": "handover.pcfg",
     "actions": {"grab": "grab.promp", "lift": "lift.promp", ...},
     "haptic_model": "haptic.onnx",          # or null: the grammar alone
     "start": [j1..j6 rad, gripper],          # where a plan starts (the sim's home)
     "built": {...}}                          # what built it (free-form, optional)

Paths are relative to the manifest's folder. Loading checks that every grammar
terminal has exactly one ProMP and the other way round, that the ProMPs are
7-dim (6 joints + gripper), and that the haptic model's actions are the
grammar's; anything wrong is a ``ConfigError`` naming the file and key.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np
import numpy.typing as npt

from hrc.errors import ConfigError
from hrc.gep import Grammar, load_grammar
from hrc.plan.haptic_model import ActionModel, HapticModel, UniformModel
from hrc.robot.promp import ProMP
from hrc.robot.promp import load as load_promp

FloatArray = npt.NDArray[np.float64]

FORMAT: Final = "hrc.task"
VERSION: Final = 1
MANIFEST: Final = "task.json"
_KNOWN: Final = frozenset(
    {"format", "version", "name", "grammar", "actions", "haptic_model", "start", "built"}
)


@dataclass(frozen=True, eq=False)
class Task:
    name: str
    grammar: Grammar
    promps: dict[str, ProMP]
    start: FloatArray  # (7,) joints + gripper
    model_path: Path | None = None
    path: Path | None = None
    built: dict[str, Any] = field(default_factory=dict)

    @property
    def actions(self) -> tuple[str, ...]:
        return self.grammar.classes

    def action_model(self, *, uniform: bool = False) -> tuple[ActionModel, str]:
        """(model, its name): the haptic model, or uniform when asked or when none."""
        if uniform or self.model_path is None:
            return UniformModel(self.actions), "uniform"
        model = HapticModel.load(self.model_path)
        if set(model.actions) != set(self.actions):
            raise ConfigError(f"haptic model actions {list(model.actions)} are not the "
                              f"grammar's {list(self.actions)}", source=str(self.model_path))
        return model, "haptic"


def _manifest_path(path: str | Path) -> Path:
    p = Path(path)
    return p / MANIFEST if p.is_dir() else p


def _rel(base: Path, value: object, src: str, key: str) -> Path:
    if not (isinstance(value, str) and value):
        raise ConfigError(f"must be a file name, got {value!r}", source=src, key=key)
    p = (base / value).resolve()
    if not p.is_file():
        raise ConfigError(f"no such file {value!r}", source=src, key=key)
    return p


def load_task(path: str | Path) -> Task:
    """Read and check a task folder (or its ``task.json``)."""
    mp = _manifest_path(path)
    src = str(mp)
    try:
        obj = json.loads(mp.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError("missing (not a task folder)", source=src) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read ({exc})", source=src) from exc
    except ValueError as exc:
        raise ConfigError(f"not JSON ({exc})", source=src) from exc
    if not isinstance(obj, dict):
        raise ConfigError("must be a JSON object", source=src)
    if obj.get("format") != FORMAT or obj.get("version") != VERSION:
        raise ConfigError(f"format/version must be {FORMAT!r}/{VERSION}, got "
                          f"{obj.get('format')!r}/{obj.get('version')!r}", source=src, key="format")
    unknown = sorted(set(obj) - _KNOWN)
    if unknown:
        raise ConfigError(f"unknown keys {unknown}", source=src)
    name = obj.get("name")
    if not (isinstance(name, str) and name):
        raise ConfigError(f"must be a non-empty string, got {name!r}", source=src, key="name")
    base = mp.parent
    grammar = load_grammar(str(_rel(base, obj.get("grammar"), src, "grammar")))
    actions = obj.get("actions")
    if not isinstance(actions, dict):
        raise ConfigError("must be an object: action -> ProMP file", source=src, key="actions")
    terms, named = set(grammar.classes), set(actions)
    if terms != named:
        raise ConfigError(f"grammar terminals {sorted(terms)} and ProMPs {sorted(named)} differ "
                          f"(missing: {sorted(terms - named)}, extra: {sorted(named - terms)})",
                          source=src, key="actions")
    promps: dict[str, ProMP] = {}
    for a in grammar.classes:
        pp = load_promp(_rel(base, actions[a], src, f"actions.{a}"))
        if pp.dims != 7:
            raise ConfigError(f"must have 7 dims (6 joints + gripper), has {pp.dims}",
                              source=src, key=f"actions.{a}")
        promps[a] = pp
    model = obj.get("haptic_model")
    model_path = None if model is None else _rel(base, model, src, "haptic_model")
    start = obj.get("start")
    if not (isinstance(start, list) and len(start) == 7
            and all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
                    for v in start)):
        raise ConfigError(f"must be 7 finite numbers (6 joints rad, gripper), got {start!r}",
                          source=src, key="start")
    built = obj.get("built", {})
    if not isinstance(built, dict):
        raise ConfigError("must be an object", source=src, key="built")
    return Task(name, grammar, promps, np.asarray(start, dtype=np.float64), model_path, mp,
                built)


def write_manifest(folder: str | Path, *, name: str, grammar: str, actions: dict[str, str],
                   haptic_model: str | None, start: npt.ArrayLike,
                   built: dict[str, Any] | None = None) -> Path:
    """Write ``task.json`` in ``folder`` (file names relative to it)."""
    p = Path(folder) / MANIFEST
    obj = {"format": FORMAT, "version": VERSION, "name": name, "grammar": grammar,
           "actions": dict(actions), "haptic_model": haptic_model,
           "start": [float(v) for v in np.asarray(start, dtype=np.float64)],
           "built": built or {}}
    p.write_text(json.dumps(obj, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    return p
