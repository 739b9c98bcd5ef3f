"""The training history written beside a model (``MODEL.history.json``).

The trainer writes it, the evaluator reads it for the loss curves; it is plain
JSON so neither side needs the other's dependencies (torch stays in hrc.train).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from hrc.errors import ConfigError

SUFFIX = ".history.json"
FORMAT = "hrc.intent.history/1"


def history_path(model_path: str | Path) -> Path:
    """Where the history of ``model_path`` lives: ``model.onnx`` -> ``model.onnx.history.json``."""
    p = Path(model_path)
    return p.with_name(p.name + SUFFIX)


@dataclass(frozen=True, slots=True)
class EpochRecord:
    epoch: int
    train_loss: float
    val_loss: float | None
    train_accuracy: float
    val_accuracy: float | None
    seconds: float
    #: The learning rate of the epoch's updates (absent in older files).
    lr: float | None = None


@dataclass(frozen=True, slots=True)
class TrainingHistory:
    """Per-epoch losses plus what a reader needs to judge them."""

    epochs: tuple[EpochRecord, ...]
    best_epoch: int
    stopped_early: bool
    classes: tuple[str, ...]
    layers: tuple[int, ...]
    n_params_keras: int
    n_params_torch: int
    train_groups: tuple[str, ...]
    val_groups: tuple[str, ...]
    config: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> str:
        d = asdict(self)
        d["format"] = FORMAT
        return json.dumps(d, indent=2, allow_nan=False)

    @classmethod
    def from_json(cls, text: str, *, source: str = "") -> TrainingHistory:
        try:
            d = json.loads(text)
        except json.JSONDecodeError as e:
            raise ConfigError(f"not valid JSON ({e.msg})", source=source) from None
        if not isinstance(d, dict) or d.get("format") != FORMAT:
            raise ConfigError(f"not a {FORMAT} file", source=source, key="format")
        try:
            epochs = tuple(EpochRecord(**e) for e in d["epochs"])
            out = cls(
                epochs=epochs,
                best_epoch=int(d["best_epoch"]),
                stopped_early=bool(d["stopped_early"]),
                classes=tuple(str(c) for c in d["classes"]),
                layers=tuple(int(h) for h in d["layers"]),
                n_params_keras=int(d["n_params_keras"]),
                n_params_torch=int(d["n_params_torch"]),
                train_groups=tuple(str(g) for g in d["train_groups"]),
                val_groups=tuple(str(g) for g in d["val_groups"]),
                config=dict(d.get("config", {})),
            )
        except (KeyError, TypeError, ValueError) as e:
            raise ConfigError(f"malformed history ({e!r})", source=source) from None
        for rec in out.epochs:
            if not (math.isfinite(rec.train_loss) and rec.train_loss >= 0):
                raise ConfigError(f"epoch {rec.epoch}: bad train_loss", source=source)
        return out

    def save(self, model_path: str | Path) -> Path:
        p = history_path(model_path)
        p.write_text(self.to_json() + "\n", encoding="utf-8")
        return p

    @classmethod
    def load(cls, model_path: str | Path) -> TrainingHistory | None:
        """The history beside ``model_path``, or None when there is none."""
        p = history_path(model_path)
        if not p.exists():
            return None
        return cls.from_json(p.read_text(encoding="utf-8"), source=str(p))
