"""Joint-space values every driver speaks: `JointState` and `JointTrajectory`.

A `JointTrajectory` is sampled like ROS trajectory_msgs: a start time `t0` [s]
on the shared clock, sample times relative to it [s], and joint positions
[rad or m], velocities [/s] and accelerations [/s^2] at each sample. Between
samples it is interpolated with cubic Hermite splines on (q, dq), and ddq
linearly, which is exact for the Ruckig profiles the planner samples densely.
Arrays are stored as read-only copies.

`JointTrajectory.path_extremes` is, per segment between samples and per
joint, the lowest and highest position and the fastest speed of that
interpolated path, exactly: it is what the safety layer checks the limits
on, the path the drivers follow rather than its samples alone.

The interpolation is `ttbot.hermite`'s cubic Hermite curve and its time
derivative: `sample`, and `positions` (many times at once, for the safety
layer's keep-out checks).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ttbot.arrays import checked_frozen_array
from ttbot.errors import RobotError
from ttbot.hermite import hermite, hermite_rate

FloatArray = NDArray[np.float64]


def _frozen(a: ArrayLike, shape: tuple[int, ...] | None = None, name: str = "array") -> FloatArray:
    def error(arr: FloatArray) -> RobotError:
        return RobotError(f"{name} has shape {arr.shape}, expected {shape}")

    return checked_frozen_array(a, shape, error, finite=False)


class PathExtremes(NamedTuple):
    """The extremes of a trajectory's interpolated path on each of its S = len(times) - 1 segments
    (from one sample to the next), per joint: arrays (S, n), times relative to `t0`.

    Attributes:
        q_low, t_low: the lowest position on the segment [rad] and when [s].
        q_high, t_high: the highest position [rad] and when [s].
        speed, t_speed: the largest |dq| [rad/s] and when [s].
    """

    q_low: FloatArray
    t_low: FloatArray
    q_high: FloatArray
    t_high: FloatArray
    speed: FloatArray
    t_speed: FloatArray


@dataclass(frozen=True)
class JointState:
    """The arm's measured state at time `t` [s].

    Attributes:
        t: time [s] on the shared clock (sim time in simulation).
        names: joint names, in order.
        q: positions [rad] (or [m] for a prismatic rail).
        dq: velocities [rad/s].
        ddq: accelerations [rad/s^2] (estimated or commanded; zeros if unknown).
        tau: joint torques [N m] applied (zeros if unknown).
    """

    t: float
    names: tuple[str, ...]
    q: FloatArray
    dq: FloatArray
    ddq: FloatArray = field(default_factory=lambda: np.zeros(0))
    tau: FloatArray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self) -> None:
        n = len(self.names)
        object.__setattr__(self, "names", tuple(self.names))
        object.__setattr__(self, "q", _frozen(self.q, (n,), "q"))
        object.__setattr__(self, "dq", _frozen(self.dq, (n,), "dq"))
        ddq = np.zeros(n) if np.size(self.ddq) == 0 else self.ddq
        tau = np.zeros(n) if np.size(self.tau) == 0 else self.tau
        object.__setattr__(self, "ddq", _frozen(ddq, (n,), "ddq"))
        object.__setattr__(self, "tau", _frozen(tau, (n,), "tau"))


@dataclass(frozen=True)
class JointTrajectory:
    """A sampled joint trajectory (positions, velocities, accelerations).

    Attributes:
        t0: start time [s] on the shared clock.
        names: joint names, in order.
        times: sample times relative to `t0` [s], strictly increasing, first 0.
        q: positions, shape (len(times), len(names)) [rad].
        dq: velocities, same shape [rad/s].
        ddq: accelerations, same shape [rad/s^2].
    """

    t0: float
    names: tuple[str, ...]
    times: FloatArray
    q: FloatArray
    dq: FloatArray
    ddq: FloatArray

    def __post_init__(self) -> None:
        object.__setattr__(self, "names", tuple(self.names))
        times = _frozen(self.times, None, "times")
        if times.ndim != 1 or times.size < 1:
            raise RobotError("trajectory needs at least one sample time")
        if times[0] != 0.0:
            raise RobotError(f"trajectory sample times start at 0 (relative to t0), not at {times[0]}")
        if times.size > 1 and not np.all(np.diff(times) > 0):
            raise RobotError("trajectory sample times must be strictly increasing")
        shape = (times.size, len(self.names))
        object.__setattr__(self, "times", times)
        for name in ("q", "dq", "ddq"):
            object.__setattr__(self, name, _frozen(getattr(self, name), shape, name))

    @property
    def duration(self) -> float:
        """Time from first to last sample [s]."""
        return float(self.times[-1])

    @property
    def t_end(self) -> float:
        """Absolute time of the last sample [s]."""
        return self.t0 + self.duration

    def sample(self, t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(q, dq, ddq) at absolute time `t` [s]; held at the ends (zero velocity after the end
        only if the last sample's velocity is zero)."""
        s = t - self.t0
        if s <= 0.0 or self.times.size == 1:
            return self.q[0].copy(), self.dq[0].copy(), self.ddq[0].copy()
        if s >= self.times[-1]:
            return self.q[-1].copy(), self.dq[-1].copy(), self.ddq[-1].copy()
        i = int(np.searchsorted(self.times, s, side="right") - 1)
        h = self.times[i + 1] - self.times[i]
        u = (s - self.times[i]) / h
        q0, q1, v0, v1 = self.q[i], self.q[i + 1], self.dq[i], self.dq[i + 1]
        q, dq = hermite(u, h, q0, v0, q1, v1), hermite_rate(u, h, q0, v0, q1, v1)
        ddq = (1 - u) * self.ddq[i] + u * self.ddq[i + 1]
        return q, dq, ddq

    def positions(self, t: FloatArray) -> FloatArray:
        """Positions (len(t), n) [rad] at the absolute times `t` [s], as `sample` gives them (held at
        the ends), for many times at once."""
        s = np.clip(np.asarray(t, dtype=np.float64) - self.t0, 0.0, self.times[-1])
        if self.times.size == 1:
            return np.repeat(self.q[:1], s.size, axis=0)
        i = np.clip(np.searchsorted(self.times, s, side="right") - 1, 0, self.times.size - 2)
        h = (self.times[i + 1] - self.times[i])[:, None]
        u = (s[:, None] - self.times[i][:, None]) / h
        return hermite(u, h, self.q[i], self.dq[i], self.q[i + 1], self.dq[i + 1])

    @cached_property
    def path_extremes(self) -> PathExtremes:
        """The lowest and highest position and the largest speed of the interpolated path on every
        segment, per joint (`PathExtremes`, read-only arrays computed once), exact up to rounding.

        On a segment of `h` [s] the path is the cubic q(u) = a u^3 + b u^2 + c u + q0 of the fraction
        u in [0, 1], with a = 2 q0 + h v0 - 2 q1 + h v1, b = -3 q0 - 2 h v0 + 3 q1 - h v1, c = h v0
        (`hermite` expanded). Its position extremes lie at the ends or at the roots of
        q'(u) = 3a u^2 + 2b u + c, its speed extremes (|q'(u)| / h) at the ends or at the root of
        q''(u) = 6a u + 2b: so each is the largest of the curve at a few candidate fractions, every
        segment and joint at once. A candidate that is no root in [0, 1] (complex, degenerate,
        outside) is clipped into it and so still lies on the path: it never overstates an extreme.
        The cost is linear in the number of samples and independent of the duration.
        """
        start, h = self.times[:-1, None], np.diff(self.times)[:, None]
        q0, q1, v0, v1 = self.q[:-1], self.q[1:], self.dq[:-1], self.dq[1:]
        # degenerate cubics give inf and NaN candidates, clipped below; a segment so long that h v
        # overflows (some 1e308 s) gives NaN extremes, which the safety layer reads as out of limits
        with np.errstate(all="ignore"):
            a = 2 * q0 + h * v0 - 2 * q1 + h * v1
            b = -3 * q0 - 2 * h * v0 + 3 * q1 - h * v1
            c = h * v0
            # the roots of 3a u^2 + 2b u + c, scaled so that squaring cannot overflow, in the stable
            # form k / A and C / k (no cancellation between -B and the discriminant's root)
            scale = np.maximum(np.maximum(np.abs(a), np.abs(b)), np.abs(c))
            scale = np.where(scale > 0, scale, 1.0)
            qa, qb, qc = 3 * a / scale, 2 * b / scale, c / scale
            k = -0.5 * (qb + np.copysign(np.sqrt(np.maximum(qb * qb - 4 * qa * qc, 0.0)), qb))
            at_q = np.stack([np.zeros_like(a), np.ones_like(a), k / qa, qc / k])
            at_v = np.stack([np.zeros_like(a), np.ones_like(a), -b / (3 * a)])
            at_q, at_v = (np.clip(np.nan_to_num(u, nan=0.0), 0.0, 1.0) for u in (at_q, at_v))
            qs = ((a * at_q + b) * at_q + c) * at_q + q0  # (4, S, n)
            vs = np.abs(((3 * a * at_v + 2 * b) * at_v + c) / h)  # (3, S, n)
        # each segment's and joint's extreme candidate, picked by index (seg, joint: the grid of both)
        seg, joint = np.ogrid[: qs.shape[1], : qs.shape[2]]
        lo, hi, fast = np.argmin(qs, 0), np.argmax(qs, 0), np.argmax(vs, 0)
        return PathExtremes(
            q_low=_frozen(qs[lo, seg, joint]),
            t_low=_frozen(start + h * at_q[lo, seg, joint]),
            q_high=_frozen(qs[hi, seg, joint]),
            t_high=_frozen(start + h * at_q[hi, seg, joint]),
            speed=_frozen(vs[fast, seg, joint]),
            t_speed=_frozen(start + h * at_v[fast, seg, joint]),
        )
