"""The swing in joint space: Ruckig from the current state to the hit state at the hit time, then a
follow-through that brakes to rest, then back to the ready pose.

Ruckig (Berscheid and Kroeger 2021, "Jerk-limited real-time trajectory generation with arbitrary
target states") computes time-optimal, jerk-limited motions between arbitrary states under the
robot's speed, acceleration and jerk limits. Its `minimum_duration` only stretches a motion: when
the fastest motion to the hit state is longer than the time left to the hit, there is no swing
for that hit point (`TooSlow`), and the planner tries another.

The phases:

1. approach: (q, dq, ddq) now -> (q_hit, dq_hit, ddq_hit) with duration exactly t_hit - t_now
   (ddq_hit: zero, or still accelerating along dq_hit, `hit_acceleration`);
2. follow-through: from the hit state, Ruckig's velocity interface brings every joint to rest
   time-optimally (the racket keeps moving through the ball, then stops);
3. return: from rest to the ready pose at rest.

`Swing.trajectory(dt)` samples the phases on a grid of `dt` [s] that contains the hit instant.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from robots.spec import RobotSpec
from robots.trajectory import JointTrajectory
from ttbot.errors import PlanningError

if TYPE_CHECKING:
    from ruckig import InputParameter, Trajectory  # ruckig itself is loaded when a swing is planned

FloatArray = NDArray[np.float64]


class TooSlow(PlanningError):
    """The fastest motion to the hit state takes longer than the time left to the hit."""

    def __init__(self, fastest_s: float, available_s: float) -> None:
        super().__init__(
            f"too slow: the fastest swing takes {fastest_s:.3f} s, the hit is in {available_s:.3f} s"
        )
        self.fastest_s = fastest_s
        self.available_s = available_s


def _input(
    spec: RobotSpec, q: FloatArray, dq: FloatArray, ddq: FloatArray, speed_fraction: float
) -> InputParameter:
    from ruckig import InputParameter

    n = spec.nq
    inp = InputParameter(n)
    inp.current_position = np.asarray(q, dtype=np.float64).tolist()
    inp.current_velocity = np.asarray(dq, dtype=np.float64).tolist()
    inp.current_acceleration = np.asarray(ddq, dtype=np.float64).tolist()
    inp.max_velocity = (speed_fraction * spec.dq_max).tolist()
    inp.max_acceleration = (speed_fraction * spec.ddq_max).tolist()
    inp.max_jerk = spec.dddq_max.tolist()
    return inp


def _calculate(spec: RobotSpec, inp: InputParameter, what: str) -> Trajectory:
    from ruckig import Result, Ruckig, Trajectory

    traj = Trajectory(spec.nq)
    result = Ruckig(spec.nq).calculate(inp, traj)
    if result not in (Result.Working, Result.Finished):
        raise PlanningError(f"Ruckig found no {what}: {result.name}")
    return traj


def approach(
    spec: RobotSpec, q: FloatArray, dq: FloatArray, ddq: FloatArray, q_hit: FloatArray, dq_hit: FloatArray,
    duration_s: float, ddq_hit: FloatArray | None = None, limit_fraction: float = 1.0,
) -> Trajectory:  # fmt: skip
    """The Ruckig motion from (q, dq, ddq) to (q_hit, dq_hit, ddq_hit) lasting exactly `duration_s` [s].

    `limit_fraction` scales the speed and acceleration limits (a margin for rounding and tracking).

    Raises:
        TooSlow: the time-optimal motion is longer than `duration_s`.
        PlanningError: Ruckig rejects the input (a target beyond the limits, say).
    """
    inp = _input(spec, q, dq, ddq, limit_fraction)
    inp.target_position = np.asarray(q_hit, dtype=np.float64).tolist()
    inp.target_velocity = np.asarray(dq_hit, dtype=np.float64).tolist()
    inp.target_acceleration = (np.zeros(spec.nq) if ddq_hit is None else np.asarray(ddq_hit)).tolist()
    inp.minimum_duration = float(duration_s)
    traj = _calculate(spec, inp, "approach")
    if traj.duration > duration_s + 1e-9:
        raise TooSlow(traj.duration, duration_s)
    return traj


def hit_acceleration(
    spec: RobotSpec, dq_hit: FloatArray, fraction: float, limit_fraction: float = 1.0
) -> FloatArray:
    """Joint accelerations [rad/s^2] at contact: still speeding up along dq_hit, by `fraction` of the
    acceleration limit, but no more than lets the speed settle below its limit under the jerk limit
    (|dq| + a^2 / (2 j) <= dq_max, with a 10 % margin on a). An approach that need not level its
    acceleration off is often shorter (not always: Ruckig's profile to it may differ)."""
    v_max, a_max = limit_fraction * spec.dq_max, limit_fraction * spec.ddq_max
    room = np.maximum(v_max - np.abs(dq_hit), 0.0)
    return np.sign(dq_hit) * np.minimum(fraction * a_max, 0.9 * np.sqrt(2.0 * spec.dddq_max * room))


def fastest_s(
    spec: RobotSpec,
    q: FloatArray,
    dq: FloatArray,
    ddq: FloatArray,
    q_to: FloatArray,
    limit_fraction: float = 1.0,
) -> float:
    """Duration [s] of the time-optimal motion from (q, dq, ddq) to rest at `q_to` [rad]."""
    n = spec.nq
    inp = _input(spec, q, dq, ddq, limit_fraction)
    inp.target_position = np.asarray(q_to, dtype=np.float64).tolist()
    inp.target_velocity = [0.0] * n
    inp.target_acceleration = [0.0] * n
    return float(_calculate(spec, inp, "motion").duration)


def brake(
    spec: RobotSpec, q: FloatArray, dq: FloatArray, ddq: FloatArray, limit_fraction: float = 1.0
) -> Trajectory:
    """Time-optimal jerk-limited stop from (q, dq, ddq): Ruckig's velocity interface to zero velocity."""
    from ruckig import ControlInterface

    inp = _input(spec, q, dq, ddq, limit_fraction)
    inp.control_interface = ControlInterface.Velocity
    inp.target_velocity = [0.0] * spec.nq
    inp.target_acceleration = [0.0] * spec.nq
    return _calculate(spec, inp, "follow-through")


def to_rest(spec: RobotSpec, q_from: FloatArray, q_to: FloatArray, limit_fraction: float = 1.0) -> Trajectory:
    """Time-optimal motion from rest at `q_from` to rest at `q_to` [rad]."""
    n = spec.nq
    inp = _input(spec, q_from, np.zeros(n), np.zeros(n), limit_fraction)
    inp.target_position = np.asarray(q_to, dtype=np.float64).tolist()
    inp.target_velocity = [0.0] * n
    inp.target_acceleration = [0.0] * n
    return _calculate(spec, inp, "return to the ready pose")


def _grid(duration: float, dt: float) -> FloatArray:
    """Times 0 to `duration` [s] in equal steps of at most `dt` [s] (both ends included)."""
    k = max(1, math.ceil(duration / dt - 1e-9))
    g: FloatArray = np.arange(k + 1, dtype=np.float64) * (duration / k)
    g[-1] = duration
    return g


def _sample(trajs: list[Trajectory], grids: list[FloatArray]) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(q, dq, ddq) of Ruckig trajectories, each at its own times [s] from its start, stacked in order:
    (sum of the grids' sizes, n) each.

    Each joint's profile is seven phases of constant jerk j_i from the states (p_i, v_i, a_i) at their
    starts: p = p_i + v_i d + a_i d^2 / 2 + j_i d^3 / 6 (d the time into the phase), evaluated for all
    times of all trajectories at once; after the last phase a joint keeps its final state's motion.
    A profile with a braking pre-phase (a start beyond the limits) is sampled by Ruckig's `at_time`."""
    prs = []  # the profiles of every joint of every trajectory, in order: row k n + j
    for traj in trajs:
        profiles = traj.profiles
        if len(profiles) != 1 or any(pr.brake.duration > 0 for pr in profiles[0]):
            each = [_sample_at_time(tr, g) for tr, g in zip(trajs, grids, strict=True)]
            return tuple(np.concatenate([o[k] for o in each]) for k in range(3))  # type: ignore[return-value]
        prs.extend(profiles[0])
    n = len(prs) // len(trajs)
    # per row: 7 phase durations, 7 jerks, and (a, v, p) at the 7 phase starts and the end, in one array
    table = np.array([pr.t + pr.j + pr.a + pr.v + pr.p for pr in prs])  # (R, 38)
    starts = np.zeros((len(prs), 8))
    np.cumsum(table[:, :7], axis=1, out=starts[:, 1:])
    jerk = np.zeros((len(prs), 8))
    jerk[:, :7] = table[:, 7:14]
    acc, vel, pos = table[:, 14:22], table[:, 22:30], table[:, 30:38]
    # every (time, joint) at once: t (T, 1) the times from their trajectory's start, rows (T, n)
    t = np.concatenate(grids)[:, None]
    rows = np.repeat(np.arange(0, len(prs), n), [g.size for g in grids])[:, None] + np.arange(n)
    # the phase of each: one search over all rows' start times laid end to end, row r shifted by r
    # times a span longer than any profile and time
    span = float(starts[:, -1].max()) + float(np.abs(t).max()) + 1.0
    flat = np.searchsorted(
        (starts + span * np.arange(len(prs))[:, None]).ravel(), t + span * rows, side="right"
    )
    i = np.clip(flat - 1 - 8 * rows, 0, 7)
    d = t - starts[rows, i]
    j, a, v, p = jerk[rows, i], acc[rows, i], vel[rows, i], pos[rows, i]
    return p + d * (v + d * (a / 2 + d * j / 6)), v + d * (a + d * j / 2), a + d * j


def _sample_at_time(traj: Trajectory, times: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    at = traj.at_time
    s = np.array([at(t) for t in times.tolist()])  # (K, 3, n)
    return s[:, 0], s[:, 1], s[:, 2]


@dataclass(frozen=True)
class Swing:
    """The three Ruckig phases of one stroke.

    Attributes:
        t0: absolute start time [s]. hit_s: time of contact after t0 [s].
        approach, follow, back: the Ruckig trajectories (the last two may be None).
    """

    t0: float
    hit_s: float
    approach: Trajectory
    follow: Trajectory | None
    back: Trajectory | None

    @property
    def duration(self) -> float:
        """Total duration [s]."""
        d = self.hit_s
        for tr in (self.follow, self.back):
            d += tr.duration if tr is not None else 0.0
        return d

    def trajectory(self, names: tuple[str, ...], dt: float = 0.002) -> JointTrajectory:
        """Sample every phase on a grid of `dt` [s] holding the hit instant and the phase joints."""
        trajs: list[Trajectory] = []
        grids: list[FloatArray] = []
        times: list[FloatArray] = []
        offset = 0.0
        for k, tr in enumerate((self.approach, self.follow, self.back)):
            if tr is None or (k > 0 and tr.duration <= 0.0):
                continue
            grid = _grid(float(tr.duration), dt)
            if times:
                grid = grid[1:]  # the join is the previous phase's last sample
            trajs.append(tr)
            grids.append(grid)
            times.append(offset + grid)
            offset += float(tr.duration)
        q, dq, ddq = _sample(trajs, grids)
        return JointTrajectory(t0=self.t0, names=names, times=np.concatenate(times), q=q, dq=dq, ddq=ddq)


def swing(
    spec: RobotSpec, t0: float, q: FloatArray, dq: FloatArray, ddq: FloatArray, q_hit: FloatArray,
    dq_hit: FloatArray, hit_s: float, q_rest: FloatArray | None = None, limit_fraction: float = 1.0,
    ddq_hit: FloatArray | None = None,
) -> Swing:  # fmt: skip
    """Approach to the hit state at exactly `hit_s` [s] after `t0`, follow through to rest, return to
    `q_rest` (default the ready pose); see the module docstring."""
    a = approach(spec, q, dq, ddq, q_hit, dq_hit, hit_s, ddq_hit, limit_fraction)
    f = brake(spec, q_hit, dq_hit, np.zeros(spec.nq) if ddq_hit is None else ddq_hit, limit_fraction)
    q_stop = np.asarray(f.at_time(f.duration)[0])
    b = to_rest(spec, q_stop, spec.q_ready if q_rest is None else q_rest, limit_fraction)
    return Swing(t0=t0, hit_s=float(a.duration), approach=a, follow=f, back=b)
