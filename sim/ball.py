"""An incoming ball's state just after release: what the launcher draws, a ball file holds and a
trial plays (world frame, SI)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ttbot.arrays import frozen_array

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Ball:
    """An incoming ball's state just after release (world frame).

    Attributes:
        pos: centre [m]. vel: velocity [m/s]. spin: angular velocity [rad/s].
        target: landing target (x, y) [m] on the opponent's half, or None for the trial's default.
        spin_type: "topspin", "backspin", "sidespin", "none" or "file" (from a ball file).
    """

    pos: FloatArray
    vel: FloatArray
    spin: FloatArray
    target: FloatArray | None = None
    spin_type: str = "file"

    def __post_init__(self) -> None:
        object.__setattr__(self, "pos", frozen_array(self.pos, (3,)))
        object.__setattr__(self, "vel", frozen_array(self.vel, (3,)))
        object.__setattr__(self, "spin", frozen_array(self.spin, (3,)))
        if self.target is not None:
            object.__setattr__(self, "target", frozen_array(self.target, (2,)))

    @property
    def speed(self) -> float:
        """Speed [m/s]."""
        return float(np.linalg.norm(self.vel))

    @property
    def spin_rate(self) -> float:
        """Spin magnitude [rad/s]."""
        return float(np.linalg.norm(self.spin))
