"""The arm interface the servo loop drives."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt


@dataclass(frozen=True)
class ArmFault:
    """A controller error: ``code`` as the xArm reports it (24 for C24)."""

    t_ns: int
    code: int
    message: str


class Arm(ABC):
    """An xArm-like arm in servo mode: the latest joint command wins."""

    @abstractmethod
    def connect(self) -> None:
        """Open the connection and enter servo mode."""

    @abstractmethod
    def servo_j(self, q: Sequence[float] | npt.NDArray[np.float64]) -> int:
        """Send 6 joint angles (rad); return the command's round trip in ns."""

    @abstractmethod
    def set_gripper(self, pos: float) -> None:
        """Send a gripper position target (0..850)."""

    @abstractmethod
    def joints(self) -> npt.NDArray[np.float64]:
        """Current 6 joint angles (rad) and gripper position: 7 floats."""

    @abstractmethod
    def stop(self) -> None:
        """Stop motion now."""

    @abstractmethod
    def recover(self) -> None:
        """Clear the controller's error and return to servo mode (an explicit step:
        nothing recovers behind the user's back)."""

    @abstractmethod
    def close(self) -> None:
        """Release the connection."""

    @property
    @abstractmethod
    def error_code(self) -> int:
        """The current controller error, 0 when none."""

    @property
    @abstractmethod
    def errors(self) -> list[ArmFault]:
        """Every fault seen since connecting, oldest first."""
