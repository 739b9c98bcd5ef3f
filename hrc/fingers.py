"""The five fingertips, in the order every array and datagram uses."""

from __future__ import annotations

from typing import Final

FINGERS: Final[tuple[str, ...]] = ("thumb", "index", "middle", "ring", "pinky")
N_FINGERS: Final[int] = len(FINGERS)
