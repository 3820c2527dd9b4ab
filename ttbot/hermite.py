"""The cubic Hermite curve of a state (position, velocity) between two samples, and its rate.

The one interpolation between samples that every package uses: `robots.trajectory` (a joint
trajectory between its samples, and the path the safety layer checks), `planning.racket` (the
outgoing ball between its RK4 steps) and `prediction.predictor` (a predicted track between its
samples).

This module imports nothing from the project; the domain packages may use it.
"""

from __future__ import annotations

from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

Value = TypeVar("Value", float, NDArray[np.float64])


def hermite(u: Any, h: Any, p0: Value, v0: Value, p1: Value, v1: Value) -> Value:
    """The cubic Hermite curve from (p0, v0) to (p1, v1) over a step of `h` [s], at the fraction `u`
    of the step (0 <= u <= 1): h00 p0 + h10 h v0 + h01 p1 + h11 h v1 with the Hermite basis
    h00 = 2u^3 - 3u^2 + 1, h10 = u^3 - 2u^2 + u, h01 = -2u^3 + 3u^2, h11 = u^3 - u^2. Floats, or
    arrays that broadcast (per time, per joint or axis); `h = 1` takes the slopes per unit of u."""
    h00, h10, h01, h11 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u, -2 * u**3 + 3 * u**2, u**3 - u**2
    return h00 * p0 + h10 * h * v0 + h01 * p1 + h11 * h * v1  # type: ignore[no-any-return]


def hermite_rate(u: Any, h: Any, p0: Value, v0: Value, p1: Value, v1: Value) -> Value:
    """The time derivative [/s] of `hermite` at the same point."""
    d00, d10, d01, d11 = 6 * u**2 - 6 * u, 3 * u**2 - 4 * u + 1, -6 * u**2 + 6 * u, 3 * u**2 - 2 * u
    return (d00 * p0 + d01 * p1) / h + d10 * v0 + d11 * v1
