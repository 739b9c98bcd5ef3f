import json

import pytest

from hrc.errors import ConfigError
from hrc.robot.intent.model_spec import (
    KEY_CLASSES,
    KEY_FEATURE_VERSION,
    KEY_MEAN,
    KEY_STD,
    KEY_THRESHOLD,
    ModelSpec,
)


def test_roundtrip():
    spec = ModelSpec(threshold=0.85, mean=tuple(float(k) for k in range(21)))
    back = ModelSpec.from_metadata(spec.to_metadata())
    assert back == spec
    assert all(isinstance(v, str) for v in spec.to_metadata().values())


def test_missing_keys_named():
    with pytest.raises(ConfigError, match=r"lacks .*classes") as e:
        ModelSpec.from_metadata({}, source="m.onnx")
    assert str(e.value).startswith("m.onnx")


@pytest.mark.parametrize(
    ("key", "value", "match"),
    [
        (KEY_FEATURE_VERSION, "2", "feature spec 2"),
        (KEY_MEAN, json.dumps([0.0] * 20), "need 21 values, got 20"),
        (KEY_STD, json.dumps([0.0] * 21), "> 0"),
        (KEY_THRESHOLD, "1.5", r"in \(0, 1\)"),
        (KEY_THRESHOLD, "0", r"in \(0, 1\)"),
        (KEY_THRESHOLD, "high", "not a number"),
        (KEY_CLASSES, "[stand", "not valid JSON"),
        (KEY_CLASSES, json.dumps(["stand", "stand"]), "distinct"),
    ],
)
def test_inconsistent(key, value, match):
    props = ModelSpec().to_metadata()
    props[key] = value
    with pytest.raises(ConfigError, match=match) as e:
        ModelSpec.from_metadata(props, source="m.onnx")
    assert e.value.key == key
