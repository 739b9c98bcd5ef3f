"""The metadata contract of an intent model, stored in ONNX ``metadata_props``.

Every value is a string (ONNX's rule); lists are JSON. A model without these
keys, or with values that contradict each other or this code's feature
version, is refused at load time with a ``ConfigError`` that names the key.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np
import numpy.typing as npt

from hrc.errors import ConfigError
from hrc.robot.intent.features import DT_INDEX, FEATURE_SPEC_VERSION, N_FEATURES, N_POSITIONS

PREFIX: Final[str] = "hrc.intent."
KEY_CLASSES: Final[str] = PREFIX + "classes"
KEY_FEATURE_VERSION: Final[str] = PREFIX + "feature_spec_version"
KEY_N_FEATURES: Final[str] = PREFIX + "n_features"
KEY_MEAN: Final[str] = PREFIX + "norm_mean"
KEY_STD: Final[str] = PREFIX + "norm_std"
KEY_THRESHOLD: Final[str] = PREFIX + "threshold"
KEY_LAYERS: Final[str] = PREFIX + "layers"
#: Where (x - mean) / std is applied; only "outside" (FeatureBuilder) exists today.
KEY_NORMALISATION: Final[str] = PREFIX + "normalisation"
NORMALISATION_OUTSIDE: Final[str] = "outside"
#: Optional (older models lack it): the largest glove pressure in the training
#: demonstrations, which explanations normalise by (docs/explanations.md).
KEY_MAX_PRESSURE: Final[str] = PREFIX + "max_pressure"
DEFAULT_MAX_PRESSURE: Final[float] = 255.0

ALL_KEYS: Final[tuple[str, ...]] = (
    KEY_CLASSES,
    KEY_FEATURE_VERSION,
    KEY_N_FEATURES,
    KEY_MEAN,
    KEY_STD,
    KEY_THRESHOLD,
    KEY_LAYERS,
    KEY_NORMALISATION,
)

THESIS_CLASSES: Final[tuple[str, ...]] = ("stand", "wave", "grab")
THESIS_LAYERS: Final[tuple[int, ...]] = (128, 64, 64, 32, 32, 16)


def max_pressure_of(features: Iterable[npt.NDArray[np.floating]]) -> float:
    """The largest raw pressure in feature matrices (T x 21, before normalisation):
    what ``max_pressure`` records; the default when there is none above 0."""
    peak = 0.0
    for x in features:
        if len(x):
            peak = max(peak, float(np.max(x[:, N_POSITIONS:DT_INDEX])))
    return peak if math.isfinite(peak) and peak > 0 else DEFAULT_MAX_PRESSURE


@dataclass(frozen=True, slots=True)
class ModelSpec:
    """What the daemon must know about a model besides its weights."""

    classes: tuple[str, ...] = THESIS_CLASSES
    layers: tuple[int, ...] = THESIS_LAYERS
    mean: tuple[float, ...] = (0.0,) * N_FEATURES
    std: tuple[float, ...] = (1.0,) * N_FEATURES
    threshold: float = 0.9
    feature_spec_version: int = FEATURE_SPEC_VERSION
    n_features: int = N_FEATURES
    normalisation: str = NORMALISATION_OUTSIDE
    max_pressure: float = DEFAULT_MAX_PRESSURE
    source: str = ""

    def __post_init__(self) -> None:
        def bad(key: str, problem: str) -> ConfigError:
            return ConfigError(problem, source=self.source, key=key)

        if self.feature_spec_version != FEATURE_SPEC_VERSION:
            raise bad(
                KEY_FEATURE_VERSION,
                f"model was built for feature spec {self.feature_spec_version}, "
                f"this code builds spec {FEATURE_SPEC_VERSION}",
            )
        if self.n_features != N_FEATURES:
            raise bad(KEY_N_FEATURES, f"must be {N_FEATURES}, got {self.n_features}")
        if len(self.classes) < 2 or len(set(self.classes)) != len(self.classes):
            raise bad(KEY_CLASSES, f"need >= 2 distinct class names, got {list(self.classes)}")
        if not self.layers or any(h <= 0 for h in self.layers):
            raise bad(KEY_LAYERS, f"need >= 1 positive layer size, got {list(self.layers)}")
        for key, values in ((KEY_MEAN, self.mean), (KEY_STD, self.std)):
            if len(values) != N_FEATURES:
                raise bad(key, f"need {N_FEATURES} values, got {len(values)}")
            if not all(math.isfinite(v) for v in values):
                raise bad(key, "values must be finite")
        if any(s <= 0 for s in self.std):
            raise bad(KEY_STD, "values must be > 0")
        if not 0.0 < self.threshold < 1.0:
            raise bad(KEY_THRESHOLD, f"must be in (0, 1), got {self.threshold}")
        if not (math.isfinite(self.max_pressure) and self.max_pressure > 0):
            raise bad(KEY_MAX_PRESSURE, f"must be finite and > 0, got {self.max_pressure}")
        if self.normalisation != NORMALISATION_OUTSIDE:
            raise bad(
                KEY_NORMALISATION,
                f"must be {NORMALISATION_OUTSIDE!r} (normalised by FeatureBuilder), "
                f"got {self.normalisation!r}",
            )

    def mean_array(self) -> npt.NDArray[np.float32]:
        return np.asarray(self.mean, dtype=np.float32)

    def std_array(self) -> npt.NDArray[np.float32]:
        return np.asarray(self.std, dtype=np.float32)

    def to_metadata(self) -> dict[str, str]:
        """The ``metadata_props`` entries (all strings)."""
        return {
            KEY_CLASSES: json.dumps(list(self.classes)),
            KEY_FEATURE_VERSION: str(self.feature_spec_version),
            KEY_N_FEATURES: str(self.n_features),
            KEY_MEAN: json.dumps(list(self.mean)),
            KEY_STD: json.dumps(list(self.std)),
            KEY_THRESHOLD: repr(self.threshold),
            KEY_LAYERS: json.dumps(list(self.layers)),
            KEY_NORMALISATION: self.normalisation,
            KEY_MAX_PRESSURE: repr(self.max_pressure),
        }

    @classmethod
    def from_metadata(cls, props: Mapping[str, str], *, source: str = "") -> ModelSpec:
        """Parse and check ``metadata_props``; ``ConfigError`` names the bad key."""
        missing = [k for k in ALL_KEYS if k not in props]
        if missing:
            raise ConfigError(
                f"model metadata lacks {', '.join(missing)} (not an hrc intent model, "
                "or built by an older tool)",
                source=source,
            )
        return cls(
            classes=tuple(_str_list(props, KEY_CLASSES, source)),
            layers=tuple(
                _int(v, KEY_LAYERS, source) for v in _json_list(props, KEY_LAYERS, source)
            ),
            mean=tuple(_float_list(props, KEY_MEAN, source)),
            std=tuple(_float_list(props, KEY_STD, source)),
            threshold=_float(props[KEY_THRESHOLD], KEY_THRESHOLD, source),
            feature_spec_version=_int(props[KEY_FEATURE_VERSION], KEY_FEATURE_VERSION, source),
            n_features=_int(props[KEY_N_FEATURES], KEY_N_FEATURES, source),
            normalisation=props[KEY_NORMALISATION],
            max_pressure=_float(
                props.get(KEY_MAX_PRESSURE, DEFAULT_MAX_PRESSURE), KEY_MAX_PRESSURE, source
            ),
            source=source,
        )


def _json_list(props: Mapping[str, str], key: str, source: str) -> list[object]:
    try:
        value = json.loads(props[key])
    except json.JSONDecodeError as e:
        raise ConfigError(f"not valid JSON ({e.msg})", source=source, key=key) from None
    if not isinstance(value, list):
        raise ConfigError("must be a JSON list", source=source, key=key)
    return value


def _str_list(props: Mapping[str, str], key: str, source: str) -> list[str]:
    values = _json_list(props, key, source)
    if not all(isinstance(v, str) for v in values):
        raise ConfigError("must be a JSON list of strings", source=source, key=key)
    return [str(v) for v in values]


def _float_list(props: Mapping[str, str], key: str, source: str) -> Sequence[float]:
    return [_float(v, key, source) for v in _json_list(props, key, source)]


def _float(value: object, key: str, source: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | str):
        raise ConfigError(f"not a number: {value!r}", source=source, key=key)
    try:
        return float(value)
    except ValueError:
        raise ConfigError(f"not a number: {value!r}", source=source, key=key) from None


def _int(value: object, key: str, source: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int | str):
        raise ConfigError(f"not an integer: {value!r}", source=source, key=key)
    try:
        return int(value)
    except ValueError:
        raise ConfigError(f"not an integer: {value!r}", source=source, key=key) from None
