"""Action-probability models for the planner: the exported haptic model, or uniform.

``HapticModel`` runs the ONNX graph of ``hrc.train.haptic`` under onnxruntime
(the intent model's session options: one thread, sequential): the robot's
haptic state (``ROBOT_HAPTIC_COLUMNS``: joints, joint torques, gripper
position and current) and the previous action give the embedding and
``p(next | state, previous)`` over ``(*actions, <end>)``. It is called once per
planned action (not per frame), so plain ``session.run`` is used, no IO binding.

``UniformModel`` gives every output the same probability: the planner then
follows the grammar alone.

``read_haptic_state(arm)`` builds the state from any ``Arm``: ``joints()``
(6 joints + gripper) and, when the arm offers ``haptic_extras()`` (joint
torques and gripper current), those; otherwise zeros. ``SimArm`` and the
``xarm`` backend do not offer them today: torques and current read 0 there
(docs/planner.md).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from hrc.demos.actions import N_ROBOT_HAPTIC
from hrc.errors import ConfigError
from hrc.plan.haptic_spec import (
    END,
    INPUT_PREVIOUS,
    INPUT_ROBOT,
    OUTPUT_EMBEDDING,
    OUTPUT_PROBS,
    HapticSpec,
)
from hrc.robot.arm.base import Arm
from hrc.robot.intent.onnx_model import make_session

FloatArray = npt.NDArray[np.float64]
F32 = npt.NDArray[np.float32]


class ActionModel(Protocol):
    """What the planner needs: ``outputs`` = ``(*actions, END)`` and their probabilities."""

    @property
    def outputs(self) -> tuple[str, ...]: ...

    def predict(self, state: npt.ArrayLike, previous: str | None) -> FloatArray: ...


@runtime_checkable
class HapticExtras(Protocol):
    """An arm that reports joint torques (6, N m) and the gripper current (A)."""

    def haptic_extras(self) -> tuple[Sequence[float], float]: ...


def read_haptic_state(arm: Arm) -> FloatArray:
    """(14,) the arm's haptic state now (module docstring)."""
    q = np.asarray(arm.joints(), dtype=np.float64)
    out = np.zeros(N_ROBOT_HAPTIC)
    out[:6] = q[:6]
    out[12] = q[6]
    if isinstance(arm, HapticExtras):
        torques, current = arm.haptic_extras()
        out[6:12] = np.asarray(torques, dtype=np.float64)[:6]
        out[13] = float(current)
    return out


def _state(state: npt.ArrayLike) -> F32:
    s = np.asarray(state, dtype=np.float32).reshape(-1)
    if s.shape != (N_ROBOT_HAPTIC,) or not np.all(np.isfinite(s)):
        raise ConfigError(f"haptic state must be {N_ROBOT_HAPTIC} finite values, "
                          f"got shape {np.shape(state)}")
    return s


class UniformModel:
    """Every action and the end equally likely: the grammar decides alone."""

    def __init__(self, actions: Sequence[str]) -> None:
        self.actions = tuple(actions)
        if not self.actions:
            raise ConfigError("a uniform model needs at least one action")

    @property
    def outputs(self) -> tuple[str, ...]:
        return (*self.actions, END)

    def predict(self, state: npt.ArrayLike, previous: str | None) -> FloatArray:
        _state(state)
        n = len(self.actions) + 1
        return np.full(n, 1.0 / n)


class HapticModel:
    """The exported embodied haptic model (module docstring)."""

    def __init__(self, session: object, spec: HapticSpec) -> None:
        self.session = session
        self.spec = spec
        n = len(spec.actions)
        self._prev = np.zeros((1, n), dtype=np.float32)
        self.last_embedding: F32 = np.zeros(spec.embedding, dtype=np.float32)

    @classmethod
    def load(cls, path: str | Path) -> HapticModel:
        src = str(path)
        if not Path(path).is_file():
            raise ConfigError("no such haptic model file", source=src)
        try:
            session = make_session(path)
        except Exception as exc:  # onnxruntime raises its own untyped errors  # noqa: BLE001
            raise ConfigError(f"onnxruntime cannot load it ({exc})", source=src) from None
        props = session.get_modelmeta().custom_metadata_map
        spec = HapticSpec.from_metadata(props, source=src)
        n = len(spec.actions)
        ins = [(i.name, list(i.shape)) for i in session.get_inputs()]
        outs = [(o.name, list(o.shape)) for o in session.get_outputs()]
        want_in = [(INPUT_ROBOT, [1, N_ROBOT_HAPTIC]), (INPUT_PREVIOUS, [1, n])]
        want_out = [(OUTPUT_EMBEDDING, [1, spec.embedding]), (OUTPUT_PROBS, [1, n + 1])]
        if ins != want_in or outs != want_out:
            raise ConfigError(f"graph inputs/outputs are {ins} / {outs}, the metadata implies "
                              f"{want_in} / {want_out}", source=src)
        return cls(session, spec)

    @property
    def actions(self) -> tuple[str, ...]:
        return self.spec.actions

    @property
    def outputs(self) -> tuple[str, ...]:
        return self.spec.outputs

    def predict(self, state: npt.ArrayLike, previous: str | None) -> FloatArray:
        """p(next | state, previous) over ``outputs``; ``previous`` None: no action yet
        (an all-zero one-hot)."""
        s = _state(state).reshape(1, -1)
        self._prev[:] = 0.0
        if previous is not None:
            if previous not in self.spec.actions:
                raise ConfigError(f"unknown previous action {previous!r} "
                                  f"(model actions: {', '.join(self.spec.actions)})")
            self._prev[0, self.spec.actions.index(previous)] = 1.0
        emb, probs = self.session.run(  # type: ignore[attr-defined]
            [OUTPUT_EMBEDDING, OUTPUT_PROBS], {INPUT_ROBOT: s, INPUT_PREVIOUS: self._prev}
        )
        self.last_embedding = np.asarray(emb[0], dtype=np.float32)
        return np.asarray(probs[0], dtype=np.float64)
