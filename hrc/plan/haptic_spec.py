"""The metadata contract of an exported haptic model (ONNX ``metadata_props``).

Written by ``hrc.train.haptic`` and checked by ``hrc.plan.haptic_model`` when a
model is loaded: what the action outputs mean, in which order the robot's haptic
state is fed, the embedding size. All values are strings (ONNX's rule); lists
are JSON.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Final

from hrc.demos.actions import ROBOT_HAPTIC_COLUMNS
from hrc.errors import ConfigError

FORMAT: Final = "hrc.haptic/1"
#: The extra output class after the actions: "the task is done".
END: Final = "<end>"
#: Graph inputs and outputs.
INPUT_ROBOT: Final = "robot"
INPUT_PREVIOUS: Final = "previous"
OUTPUT_EMBEDDING: Final = "embedding"
OUTPUT_PROBS: Final = "probs"
_NAME: Final = re.compile(r"[a-z][a-z0-9_]{0,31}")
_KEYS: Final = ("hrc.haptic.format", "hrc.haptic.actions", "hrc.haptic.robot_inputs",
                "hrc.haptic.embedding")


@dataclass(frozen=True, slots=True)
class HapticSpec:
    """``actions``: the predictor's outputs are ``(*actions, END)``; its ``previous``
    input is a one-hot over ``actions``. ``robot_inputs``: the robot state columns."""

    actions: tuple[str, ...]
    embedding: int = 8
    robot_inputs: tuple[str, ...] = ROBOT_HAPTIC_COLUMNS
    summary: str = "{}"
    source: str = ""

    def __post_init__(self) -> None:
        if not self.actions or len(set(self.actions)) != len(self.actions):
            raise ConfigError(f"need distinct action names, got {self.actions}",
                              source=self.source, key="hrc.haptic.actions")
        for a in self.actions:
            if not _NAME.fullmatch(a):
                raise ConfigError(f"action names must match [a-z][a-z0-9_]*, got {a!r}",
                                  source=self.source, key="hrc.haptic.actions")
        if tuple(self.robot_inputs) != ROBOT_HAPTIC_COLUMNS:
            raise ConfigError(f"robot inputs must be {list(ROBOT_HAPTIC_COLUMNS)}, "
                              f"got {list(self.robot_inputs)}",
                              source=self.source, key="hrc.haptic.robot_inputs")
        if not 1 <= self.embedding <= 1024:
            raise ConfigError(f"embedding size must be in 1..1024, got {self.embedding}",
                              source=self.source, key="hrc.haptic.embedding")

    @property
    def outputs(self) -> tuple[str, ...]:
        return (*self.actions, END)

    def to_metadata(self) -> dict[str, str]:
        return {
            "hrc.haptic.format": FORMAT,
            "hrc.haptic.actions": json.dumps(list(self.actions)),
            "hrc.haptic.robot_inputs": json.dumps(list(self.robot_inputs)),
            "hrc.haptic.embedding": str(self.embedding),
            "hrc.haptic.summary": self.summary,
        }

    @classmethod
    def from_metadata(cls, props: Mapping[str, str], *, source: str = "") -> HapticSpec:
        missing = [k for k in _KEYS if k not in props]
        if missing:
            raise ConfigError(f"model metadata lacks {', '.join(missing)} "
                              "(not an hrc haptic model)", source=source)
        if props["hrc.haptic.format"] != FORMAT:
            raise ConfigError(f"must be {FORMAT!r}, got {props['hrc.haptic.format']!r}",
                              source=source, key="hrc.haptic.format")
        actions = _str_list(props["hrc.haptic.actions"], source, "hrc.haptic.actions")
        inputs = _str_list(props["hrc.haptic.robot_inputs"], source, "hrc.haptic.robot_inputs")
        try:
            emb = int(props["hrc.haptic.embedding"])
        except ValueError:
            raise ConfigError("must be an integer", source=source,
                              key="hrc.haptic.embedding") from None
        return cls(tuple(actions), emb, tuple(inputs), props.get("hrc.haptic.summary", "{}"),
                   source)


def _str_list(text: str, source: str, key: str) -> Sequence[str]:
    try:
        v = json.loads(text)
    except ValueError:
        raise ConfigError("not JSON", source=source, key=key) from None
    if not (isinstance(v, list) and all(isinstance(s, str) for s in v)):
        raise ConfigError("must be a JSON list of strings", source=source, key=key)
    return v
