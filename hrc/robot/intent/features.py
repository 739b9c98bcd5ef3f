"""The 21 model inputs built from FRAME datagrams, in the thesis order.

15 fingertip coordinates (thumb xyz .. pinky xyz, mm, table frame), 5 pressures
(0..255) and the seconds since the previous sample (0 for the first sample of a
sequence). Normalisation ((x - mean) / std) happens here, outside the ONNX
graph, so the same vector feeds onnxruntime, the numpy reference and training.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Final

import numpy as np
import numpy.typing as npt

from hrc.fingers import N_FINGERS
from hrc.wire.frame import FrameDatagram

#: Bump when the meaning or order of the features changes: models record it.
FEATURE_SPEC_VERSION: Final[int] = 1
N_POSITIONS: Final[int] = 3 * N_FINGERS
N_PRESSURES: Final[int] = N_FINGERS
N_FEATURES: Final[int] = N_POSITIONS + N_PRESSURES + 1
DT_INDEX: Final[int] = N_FEATURES - 1

FEATURE_NAMES: Final[tuple[str, ...]] = (
    *(f"{f}_{a}" for f in ("thumb", "index", "middle", "ring", "pinky") for a in "xyz"),
    *(f"{f}_pressure" for f in ("thumb", "index", "middle", "ring", "pinky")),
    "dt_s",
)
assert len(FEATURE_NAMES) == N_FEATURES

FloatArray = npt.NDArray[np.float32]


class FeatureBuilder:
    """Fills one preallocated float32 vector per sample; no allocation per step.

    ``build`` and ``from_frame`` return a view of the same buffer: copy it if
    it must outlive the next call. A change of session id (``from_frame``) or a
    call to ``reset`` starts a new sequence, whose first dt is 0.
    """

    def __init__(
        self,
        mean: Sequence[float] | npt.NDArray[np.floating] | None = None,
        std: Sequence[float] | npt.NDArray[np.floating] | None = None,
    ) -> None:
        self._out: FloatArray = np.zeros(N_FEATURES, dtype=np.float32)
        self._mean: FloatArray | None = None
        self._inv_std: FloatArray | None = None
        if (mean is None) != (std is None):
            raise ValueError("give both mean and std, or neither")
        if mean is not None and std is not None:
            m = np.asarray(mean, dtype=np.float32)
            s = np.asarray(std, dtype=np.float32)
            if m.shape != (N_FEATURES,) or s.shape != (N_FEATURES,):
                raise ValueError(f"mean and std need {N_FEATURES} values each")
            if not (np.all(np.isfinite(m)) and np.all(np.isfinite(s)) and np.all(s > 0)):
                raise ValueError("mean must be finite and std finite and > 0")
            self._mean = m
            # Multiplying by a precomputed reciprocal is cheaper than dividing per step.
            self._inv_std = (1.0 / s).astype(np.float32)
        self._prev_t_ns: int | None = None
        self._session_id: int | None = None

    @property
    def normalised(self) -> bool:
        return self._mean is not None

    def reset(self) -> None:
        """Start a new sequence: the next sample gets dt = 0."""
        self._prev_t_ns = None
        self._session_id = None

    def build(
        self,
        positions: Sequence[float] | FloatArray,
        pressures: Sequence[int] | npt.NDArray[np.integer],
        t_glove_ns: int,
    ) -> FloatArray:
        """The (normalised) feature vector of one sample, as a view of the buffer."""
        out = self._out
        out[:N_POSITIONS] = positions
        out[N_POSITIONS:DT_INDEX] = pressures
        prev = self._prev_t_ns
        # A clock that steps back is treated like the start of a sequence, not as negative time.
        out[DT_INDEX] = 0.0 if prev is None or t_glove_ns < prev else (t_glove_ns - prev) * 1e-9
        self._prev_t_ns = t_glove_ns
        if self._mean is not None and self._inv_std is not None:
            np.subtract(out, self._mean, out=out)
            np.multiply(out, self._inv_std, out=out)
        return out

    def from_frame(self, frame: FrameDatagram) -> FloatArray:
        """Features of a decoded FRAME; a new session id restarts the sequence."""
        if frame.session_id != self._session_id:
            self.reset()
            self._session_id = frame.session_id
        return self.build(frame.positions, frame.pressures, frame.t_glove_ns)
