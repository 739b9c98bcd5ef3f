"""The bundled models: an intent LSTM and the wave/grab response ProMPs.

Built from synthetic demonstrations by ``hrc-robot build-models`` (``make
models``); ``manifest.json`` holds the recipe and the held-out evaluation.
They let a newcomer run the whole system (``hrc-robot demo``) before teaching
it anything; a lab trains its own from recorded demonstrations.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from hrc.errors import ConfigError

INTENT = "intent.onnx"
RESPONSES = {"wave": "wave.promp", "grab": "grab.promp"}


def bundled(name: str) -> Path:
    """Path of a bundled model file (``intent.onnx``, ``wave.promp``, ...)."""
    path = Path(str(resources.files(__name__).joinpath(name)))
    if not path.is_file():
        raise ConfigError(
            f"bundled model {name} is missing: rebuild with `make models` "
            "(hrc-robot build-models --out hrc/models)"
        )
    return path
