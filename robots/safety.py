"""The safety layer: what a trajectory must satisfy before any driver executes it.

This is the one place the rules are written; the planner (`planning.stroke`) checks its own plans
with the same `SafetyLayer`, and the drivers' `Commander` checks every trajectory it is handed.
`SafetyLayer.check(trajectory, state)` raises `SafetyViolation` (with the reason: which limit,
which joint or body, at what time) when the trajectory

* has other joints than the robot's, or non-finite samples;
* leaves the position limits, or exceeds the speed or acceleration limits:
  at every sample (with a relative tolerance for rounding), and positions and
  speeds also on the path between samples, the cubic Hermite the drivers
  follow (`JointTrajectory.path_extremes`, exact per segment, so the cost is
  linear in the sample count and independent of the duration; the
  acceleration feed-forward is interpolated linearly, so its samples are its
  extremes);
* starts far from the arm's current state (sampled at the state's time:
  position and speed differences beyond `start_tolerance_*`), or ends before now;
* takes a link or the racket into a keep-out box.

Keep-out boxes are axis-aligned in the world frame and are configuration
(`SafetyConfig.keep_out`, none by default): this package knows no table. The
integration builds the cell's boxes (`planning.keep_out.table_keep_out`: the
volume below the playing surface over the table, a layer above the floor, the
net, from `prediction.table`'s dimensions) and hands them to the planner, the
drivers and the bridge alike. The arm is represented by the spheres of
`robots.kinematics` (on the joint origins from the shoulder outward, at the
middle of the upper arm and forearm, and on the blade's rim and centre; their
radii are the links' half-widths, so the check is conservative by a few
centimetres); a point is inside a box when its sphere overlaps it, i.e. the
box grown by the radius holds the centre (strictly). `margin_m` grows every
sphere further: the planner checks its plans with 3 mm more than the
drivers, so that a driver checking from a later state accepts them.
The keep-out boxes are checked from now (the state's time, else the start)
to the trajectory's end at poses spaced by motion, not by time: between two
checked poses no joint moves further than it would in `collision_check_dt_s`
at its speed limit (10 ms: at the 6.3 rad/s of A1 the racket moves about
7 cm in that time, hence the sphere margins); each segment's largest speed on
the interpolated path bounds how far it goes. A trajectory at rest is two
poses however long it lasts; one that needs more than `max_keep_out_poses`
(5000 poses, about 50 s of motion at the speed limit, some 40 ms of forward
kinematics) is rejected, so the check's cost is bounded whatever is sent.
The poses are the trajectory interpolated as the drivers interpolate it
(`JointTrajectory.positions`), however densely it is sampled.

`check` is the whole verdict; `check_path` is all of it but the start, which
depends on the arm's state: a caller that checks off its control loop (the
bridge) gets a `CheckedTrajectory` and hands it to `Commander.submit_checked`,
which checks the start against the state of the moment.

`lowest_heights` is the keep-out rule linearised for the IK: the height a
sphere must keep to stay above every box under it (it takes every box for one
standing on the floor, as the table's, the net's and the floor layer are; the
exact check above still judges the pose the IK finds).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from robots.kinematics import ArmKinematics
from robots.spec import RobotSpec
from robots.trajectory import JointState, JointTrajectory
from ttbot.config import check, check_positive
from ttbot.errors import SafetyViolation

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, kw_only=True)
class KeepOutBox:
    """An axis-aligned box in the world frame that no part of the arm may enter.

    Attributes:
        name: what it protects ("table", "floor", "net").
        lo: minimum corner (x, y, z) [m].
        hi: maximum corner (x, y, z) [m].
    """

    name: str
    lo: tuple[float, float, float]
    hi: tuple[float, float, float]

    def __post_init__(self) -> None:
        check(len(self.lo) == 3 and len(self.hi) == 3, self, "lo/hi", "3 numbers each", (self.lo, self.hi))
        check(all(a < b for a, b in zip(self.lo, self.hi, strict=True)), self, "lo", "below hi", self.lo)


@dataclass(frozen=True, kw_only=True)
class SafetyConfig:
    """Limits the safety layer applies on top of the robot's own.

    Attributes:
        keep_out: boxes no part of the arm may enter (world frame); none by default (the module
            docstring says who builds the table's).
        start_tolerance_q: largest |q_traj(t_now) - q_now| accepted [rad] ([m] for a rail).
        start_tolerance_dq: largest |dq_traj(t_now) - dq_now| accepted [rad/s].
        limit_tolerance: relative tolerance on speed and acceleration limits at the samples [-].
        path_speed_tolerance: relative tolerance on the speed limits between samples [-]: the cubic
            Hermite through the samples of a jerk-limited profile that reaches a speed limit
            overshoots it a little (full-limit Ruckig swings of the KR 6: by 1.3e-5 sampled every
            2 ms, 8.5e-5 every 5 ms, 1.1e-3 every 20 ms; the planner keeps 1 % below the limits).
        position_tolerance: absolute tolerance on position limits [rad].
        collision_check_dt_s: the keep-out checks are no further apart than each joint moves in this
            time at its speed limit [s] (module docstring).
        max_keep_out_poses: the most poses the keep-out check evaluates for one trajectory [-]; one
            that moves further is rejected.
    """

    keep_out: tuple[KeepOutBox, ...] = ()
    start_tolerance_q: float = 0.1
    start_tolerance_dq: float = 1.0
    limit_tolerance: float = 1e-6
    path_speed_tolerance: float = 2e-3
    position_tolerance: float = 1e-9
    collision_check_dt_s: float = 0.01
    max_keep_out_poses: int = 5000

    def __post_init__(self) -> None:
        check_positive(self, "start_tolerance_q", "start_tolerance_dq", "collision_check_dt_s")
        check(self.limit_tolerance >= 0, self, "limit_tolerance", ">= 0", self.limit_tolerance)
        check(self.path_speed_tolerance >= 0, self, "path_speed_tolerance", ">= 0", self.path_speed_tolerance)
        check(self.position_tolerance >= 0, self, "position_tolerance", ">= 0", self.position_tolerance)
        check(self.max_keep_out_poses >= 2, self, "max_keep_out_poses", ">= 2", self.max_keep_out_poses)
        boxes = tuple(b if isinstance(b, KeepOutBox) else KeepOutBox(**b) for b in self.keep_out)
        object.__setattr__(self, "keep_out", boxes)


def lowest_heights(boxes: Sequence[KeepOutBox], points: FloatArray, radii: FloatArray) -> FloatArray:
    """The lowest height [m] each sphere (centres `points` (K, 3) [m], `radii` (K,) [m]) may take to
    stay above every box under it: the highest top of the boxes whose footprint, grown by the
    sphere's radius, holds the centre (strictly), plus the radius; -inf where there is none."""
    return BoxTops(boxes, radii)(points)


class BoxTops:
    """`lowest_heights` for fixed boxes and sphere radii (K,) [m], the grown footprints computed once:
    `BoxTops(boxes, radii)(points)` is `lowest_heights(boxes, points, radii)`, for a caller that asks
    it at every step (the IK)."""

    def __init__(self, boxes: Sequence[KeepOutBox], radii: FloatArray) -> None:
        lo = np.array([b.lo for b in boxes]).reshape(-1, 3)
        hi = np.array([b.hi for b in boxes]).reshape(-1, 3)
        r = np.asarray(radii, dtype=np.float64)[:, None]
        self._x_lo, self._x_hi = lo[:, 0] - r, hi[:, 0] + r  # (K, boxes)
        self._y_lo, self._y_hi = lo[:, 1] - r, hi[:, 1] + r
        self._tops, self._radii = hi[:, 2], r[:, 0]

    def __call__(self, points: FloatArray) -> FloatArray:
        """The lowest heights [m] of the spheres centred at `points` (K, 3) [m]."""
        x, y = points[:, 0:1], points[:, 1:2]
        under = (x > self._x_lo) & (x < self._x_hi) & (y > self._y_lo) & (y < self._y_hi)
        top: FloatArray = np.max(np.where(under, self._tops, -np.inf), axis=1, initial=-np.inf)
        return top + self._radii


@dataclass(frozen=True)
class CheckedTrajectory:
    """A trajectory `layer` found safe from `t_from` [s] to its end, all but its start
    (`SafetyLayer.check_path`); `Commander.submit_checked` checks the start against the state."""

    trajectory: JointTrajectory
    t_from: float
    layer: SafetyLayer


class SafetyLayer:
    """Checks trajectories against a robot's limits and the keep-out zones.

    Args:
        spec: the robot.
        config: the rules (default: `SafetyConfig()`, no keep-out boxes).
        margin_m: added to every sphere's radius [m] (0 for a driver; the planner's own check
            uses a little more, see the module docstring).
        kinematics: the arm's kinematics to evaluate the spheres with (default: its own).
    """

    def __init__(
        self, spec: RobotSpec, config: SafetyConfig | None = None, *, margin_m: float = 0.0,
        kinematics: ArmKinematics | None = None,
    ) -> None:  # fmt: skip
        self.spec = spec
        self.config = config or SafetyConfig()
        self.margin_m = float(margin_m)
        self.kinematics = kinematics or ArmKinematics(spec)
        sp = self.kinematics.spheres
        self._labels, self._radii = list(sp.labels), sp.radii
        lo = np.array([b.lo for b in self.config.keep_out]).reshape(-1, 3)
        hi = np.array([b.hi for b in self.config.keep_out]).reshape(-1, 3)
        # keep-out boxes grown by each sphere's radius and the margin: (N, K, 3)
        grow = (self._radii + self.margin_m)[:, None, None]
        self._lo_r = lo[None, :, :] - grow
        self._hi_r = hi[None, :, :] + grow

    def spheres(self, q: FloatArray) -> tuple[FloatArray, FloatArray, list[str]]:
        """Centres (N, 3) [m], radii (N,) [m] and names of the spheres standing for the arm at `q`."""
        return self.kinematics.sphere_centres(q)[0], self._radii, self._labels

    def check_pose(self, q: FloatArray, t: float | None = None) -> None:
        """Raise `SafetyViolation` if any part of the arm at `q` lies in a keep-out box."""
        centres = self.kinematics.sphere_centres(q)
        self._check_centres(centres, np.array([0.0 if t is None else t]), t is not None)

    def _check_centres(self, centres: FloatArray, times: FloatArray, timed: bool = True) -> None:
        """`centres` (P, N, 3) of P poses at `times` (P,) [s]: raise at the first pose in a keep-out box."""
        inside = np.ones((*centres.shape[:2], self._lo_r.shape[1]), dtype=bool)  # (P, N, K)
        for ax in range(3):  # each sphere's centre strictly within each grown box, one axis at a time
            x = centres[:, :, ax, None]
            inside &= (x > self._lo_r[:, :, ax]) & (x < self._hi_r[:, :, ax])
        if np.any(inside):
            p, i, k = np.argwhere(inside)[0]
            when = f" at t = {times[p]:.3f} s" if timed else ""
            raise SafetyViolation(
                f"keep-out: {self._labels[i]} enters the {self.config.keep_out[k].name} zone{when} "
                f"(point {np.round(centres[p, i], 3).tolist()} m)"
            )

    def check(self, traj: JointTrajectory, state: JointState | None = None) -> None:
        """Raise `SafetyViolation` unless `traj` is safe to execute from `state` (see the module doc)."""
        self._check_limits(traj)
        if state is not None:
            self.check_start(traj, state)
        self._check_keep_out(traj, traj.t0 if state is None else state.t)

    def check_path(self, traj: JointTrajectory, t_from: float) -> CheckedTrajectory:
        """Everything `check` checks but the start (the limits, the keep-out boxes from `t_from` [s]
        on), for a caller that checks off its control loop; raise `SafetyViolation`, else the
        trajectory marked as checked, for `Commander.submit_checked`."""
        self._check_limits(traj)
        if traj.t_end < t_from:
            raise SafetyViolation(f"trajectory ended at t = {traj.t_end:.3f} s, before now ({t_from:.3f} s)")
        self._check_keep_out(traj, t_from)
        return CheckedTrajectory(traj, t_from, self)

    def _check_limits(self, traj: JointTrajectory) -> None:
        """The joints, finiteness, and the limits at the samples and on the path between them."""
        s, c = self.spec, self.config
        if traj.names != s.joint_names:
            raise SafetyViolation(f"trajectory joints {traj.names} are not the robot's {s.joint_names}")
        for name in ("q", "dq", "ddq"):
            arr = getattr(traj, name)
            if not np.all(np.isfinite(arr)):
                i = int(np.argwhere(~np.isfinite(arr))[0][0])
                raise SafetyViolation(
                    f"trajectory {name} is not finite at sample {i} (t = {traj.times[i]:.3f} s)"
                )
        if not np.isfinite(traj.t0):
            raise SafetyViolation("trajectory start time is not finite")
        tol = c.position_tolerance
        self._limit(traj, traj.q < s.q_min - tol, "below its lower position limit", s.q_min)
        self._limit(traj, traj.q > s.q_max + tol, "above its upper position limit", s.q_max)
        rel = 1.0 + c.limit_tolerance
        self._limit(traj, np.abs(traj.dq) > s.dq_max * rel, "over its speed limit", s.dq_max, traj.dq)
        self._limit(
            traj, np.abs(traj.ddq) > s.ddq_max * rel, "over its acceleration limit", s.ddq_max, traj.ddq
        )
        # between samples, written as "not within" so that an extreme that overflowed into NaN (a
        # segment of some 1e308 s) counts as outside
        ext = traj.path_extremes
        low, high = ~(ext.q_low >= s.q_min - tol), ~(ext.q_high <= s.q_max + tol)
        self._path_limit(low, "below its lower position limit", ext.q_low, ext.t_low, s.q_min)
        self._path_limit(high, "above its upper position limit", ext.q_high, ext.t_high, s.q_max)
        fast = ~(ext.speed <= s.dq_max * (1.0 + c.path_speed_tolerance))
        self._path_limit(fast, "over its speed limit", ext.speed, ext.t_speed, s.dq_max)

    def _check_keep_out(self, traj: JointTrajectory, t_from: float) -> None:
        """No part of the arm in a keep-out box from `t_from` [s] (or the start) to the end."""
        if not self.config.keep_out:
            return
        times, qs = self._collision_samples(traj, max(traj.t0, t_from))
        self._check_centres(self.kinematics.sphere_centres(qs), times - traj.t0)

    def _collision_samples(self, traj: JointTrajectory, t_start: float) -> tuple[FloatArray, FloatArray]:
        """The absolute times [s] from `t_start` to the end at which the keep-out boxes are checked,
        and the configurations there [rad]: spaced so that no joint moves between two of them
        further than in `collision_check_dt_s` at its speed limit (module docstring); raise
        `SafetyViolation` if that takes more than `max_keep_out_poses` poses.

        Each segment's largest speed on the path (`path_extremes`) per joint, over the joint's limit
        and the time step, is its rate of poses [1/s]; the poses are equally spaced in the running
        sum of that rate (the "progress") and mapped back to time, linearly on each segment."""
        c = self.config
        if traj.times.size == 1:
            return np.array([t_start]), traj.q[:1].copy()
        rate = np.max(traj.path_extremes.speed / self.spec.dq_max, axis=1) / c.collision_check_dt_s
        progress = np.concatenate([[0.0], np.cumsum(np.diff(traj.times) * rate)])
        s_from = float(np.clip(t_start - traj.t0, 0.0, traj.duration))
        span = progress[-1] - float(np.interp(s_from, traj.times, progress))
        if not span <= c.max_keep_out_poses - 1:  # also catches a span that is not finite
            raise SafetyViolation(
                f"keep-out: the trajectory moves too far to check ({span:.3g} poses needed, at most "
                f"{c.max_keep_out_poses}; at the speed limit that is "
                f"{c.max_keep_out_poses * c.collision_check_dt_s:.0f} s of motion)"
            )
        grid = np.linspace(progress[-1] - span, progress[-1], max(2, int(np.ceil(span)) + 1))
        s = np.clip(np.interp(grid, progress, traj.times), s_from, traj.duration)
        times = traj.t0 + s
        return times, traj.positions(times)

    def check_start(self, traj: JointTrajectory, state: JointState) -> None:
        """Raise `SafetyViolation` unless `traj` at the state's time is within the start tolerances of
        `state` and has not ended before it."""
        c, s = self.config, self.spec
        if state.names != s.joint_names:
            raise SafetyViolation(f"state joints {state.names} are not the robot's {s.joint_names}")
        if traj.t_end < state.t:
            raise SafetyViolation(f"trajectory ended at t = {traj.t_end:.3f} s, before now ({state.t:.3f} s)")
        q, dq, _ = traj.sample(state.t)
        for label, diff, lim in (
            ("position", np.abs(q - state.q), c.start_tolerance_q),
            ("speed", np.abs(dq - state.dq), c.start_tolerance_dq),
        ):
            if np.any(diff > lim):
                j = int(np.argmax(diff))
                raise SafetyViolation(
                    f"trajectory starts far from the current state: {s.joint_names[j]} {label} differs by "
                    f"{diff[j]:.3f} at t = {state.t:.3f} s (tolerance {lim})"
                )

    def _limit(
        self, traj: JointTrajectory, bad: NDArray[np.bool_], what: str, lim: FloatArray,
        val: FloatArray | None = None,
    ) -> None:  # fmt: skip
        if np.any(bad):
            i, j = np.argwhere(bad)[0]
            v = (traj.q if val is None else val)[i, j]
            raise SafetyViolation(
                f"{self.spec.joint_names[j]} is {what} at t = {traj.times[i]:.3f} s "
                f"({v:.4f}, limit {lim[j]:.4f})"
            )

    def _path_limit(
        self, bad: NDArray[np.bool_], what: str, val: FloatArray, when: FloatArray, lim: FloatArray
    ) -> None:
        """Raise at the first segment and joint of `bad` (S, n), with the path's value `val` there and
        its time `when` relative to t0 [s]."""
        if np.any(bad):
            i, j = np.argwhere(bad)[0]
            raise SafetyViolation(
                f"{self.spec.joint_names[j]} is {what} between samples {i} and {i + 1}, at "
                f"t = {when[i, j]:.3f} s ({val[i, j]:.4f}, limit {lim[j]:.4f})"
            )
