"""Prediction values: `BallState` and `BallPrediction` (DESIGN.md "Messages").

All in the world frame, SI. Arrays are read-only copies.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ttbot.arrays import frozen_array

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class BallState:
    """A ball's state: position [m], velocity [m/s], spin (angular velocity) [rad/s] at time t [s]."""

    t: float
    pos: FloatArray
    vel: FloatArray
    spin: FloatArray

    def __post_init__(self) -> None:
        for name in ("pos", "vel", "spin"):
            object.__setattr__(self, name, frozen_array(getattr(self, name), (3,)))


@dataclass(frozen=True)
class BallPrediction:
    """What the predictor says about the ball.

    Attributes:
        t: time of the estimate [s].
        seq: sequence number of the observation it follows.
        state: estimated ball state at `t`.
        cov: 9x9 covariance of (pos [m], vel [m/s], spin [rad/s]).
        times: predicted sample times [s] (absolute), shape (K,).
        samples: predicted positions [m], shape (K, 3); velocities in `sample_vel` [m/s].
        sample_vel: predicted velocities [m/s], shape (K, 3).
        bounce_t: time of the first predicted table bounce [s] (of a serve, heading for the robot after
            a bounce on the server's half: its bounce on the robot's half), or NaN if none within the
            horizon.
        bounce_pos: ball centre at that bounce [m] (NaN if none).
        crossing_t: time the ball is predicted to cross the hitting plane [s] (NaN if none).
        crossing_pos: ball centre at that crossing [m] (NaN if none).
        model: "physics", "lstm" or "hybrid".
        version: model version string (weights card hash, or "physics-1").
    """

    t: float
    seq: int
    state: BallState
    cov: FloatArray
    times: FloatArray
    samples: FloatArray
    sample_vel: FloatArray
    bounce_t: float
    bounce_pos: FloatArray
    crossing_t: float
    crossing_pos: FloatArray
    model: str
    version: str

    def __post_init__(self) -> None:
        for name in ("cov", "times", "samples", "sample_vel", "bounce_pos", "crossing_pos"):
            object.__setattr__(self, name, frozen_array(getattr(self, name)))
