"""The safety layer: what a trajectory must satisfy before any driver executes it.

This is the one place the rules are written; the planner (`planning.stroke`) checks its own plans
with the same `SafetyLayer`, and the drivers' `Commander` checks every trajectory it is handed.
`SafetyLayer.check(trajectory, state)` raises `SafetyViolation` (with the reason: which limit,
which joint or body, at what time) when the trajectory

* has other joints than the robot's, or non-finite samples;
* leaves the position limits, or exceeds the speed or acceleration limits
  (checked at every sample, with a relative tolerance for rounding);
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
to the trajectory's end at instants `collision_check_dt_s` apart or less
(10 ms: at the 6.3 rad/s of A1 the racket moves about 7 cm in that time,
hence the sphere margins), the trajectory interpolated there as the drivers
interpolate it (`JointTrajectory.positions`), however densely it is sampled.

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
        limit_tolerance: relative tolerance on speed and acceleration limits [-].
        position_tolerance: absolute tolerance on position limits [rad].
        collision_check_dt_s: spacing of the keep-out checks along the trajectory [s].
    """

    keep_out: tuple[KeepOutBox, ...] = ()
    start_tolerance_q: float = 0.1
    start_tolerance_dq: float = 1.0
    limit_tolerance: float = 1e-6
    position_tolerance: float = 1e-9
    collision_check_dt_s: float = 0.01

    def __post_init__(self) -> None:
        check_positive(self, "start_tolerance_q", "start_tolerance_dq", "collision_check_dt_s")
        check(self.limit_tolerance >= 0, self, "limit_tolerance", ">= 0", self.limit_tolerance)
        check(self.position_tolerance >= 0, self, "position_tolerance", ">= 0", self.position_tolerance)
        boxes = tuple(b if isinstance(b, KeepOutBox) else KeepOutBox(**b) for b in self.keep_out)
        object.__setattr__(self, "keep_out", boxes)


def lowest_heights(boxes: Sequence[KeepOutBox], points: FloatArray, radii: FloatArray) -> FloatArray:
    """The lowest height [m] each sphere (centres `points` (K, 3) [m], `radii` (K,) [m]) may take to
    stay above every box under it: the highest top of the boxes whose footprint, grown by the
    sphere's radius, holds the centre (strictly), plus the radius; -inf where there is none."""
    lo = np.array([b.lo for b in boxes]).reshape(-1, 3)
    hi = np.array([b.hi for b in boxes]).reshape(-1, 3)
    r = radii[:, None]
    x, y = points[:, 0:1], points[:, 1:2]
    under = (x > lo[:, 0] - r) & (x < hi[:, 0] + r) & (y > lo[:, 1] - r) & (y < hi[:, 1] + r)
    top: FloatArray = np.max(np.where(under, hi[:, 2], -np.inf), axis=1, initial=-np.inf)
    return top + radii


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
        if state is not None:
            self._check_start(traj, state)
        times, qs = self._collision_samples(traj, traj.t0 if state is None else max(traj.t0, state.t))
        self._check_centres(self.kinematics.sphere_centres(qs), times - traj.t0)

    def _collision_samples(self, traj: JointTrajectory, t_start: float) -> tuple[FloatArray, FloatArray]:
        """The absolute times [s] from `t_start` to the end, at most `collision_check_dt_s` apart, at
        which the keep-out boxes are checked, and the configurations there [rad]."""
        n = max(2, int(np.ceil((traj.t_end - t_start) / self.config.collision_check_dt_s)) + 1)
        times = np.linspace(t_start, traj.t_end, n)
        return times, traj.positions(times)

    def _check_start(self, traj: JointTrajectory, state: JointState) -> None:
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
