"""A fast check that a planned trajectory passes `robots.safety.SafetyLayer`, for every re-plan.

The same rules as the safety layer (its module docstring), with the same spheres standing for the
arm and the same keep-out boxes, evaluated in bulk: the trajectory is interpolated at all check
times at once (the cubic Hermite of `JointTrajectory.sample`, vectorised), the forward kinematics
of all check times at once (`BatchKinematics`, numpy on the Pinocchio model's placements and axes,
about ten times faster than a Pinocchio call per time from Python), and the spheres tested against
the boxes as arrays. A `margin_m` is
added to every sphere so that rounding cannot separate the two verdicts. `HitPlanner` runs this on
each plan it emits (and, when configured, the safety layer itself as well).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from robots.safety import ARM_SPHERES, RIM_OFFSETS, RIM_RADIUS, SafetyConfig
from robots.spec import RobotSpec, pinocchio_model
from robots.trajectory import JointState, JointTrajectory
from ttbot.errors import PlanningError

FloatArray = NDArray[np.float64]


def sample_many(traj: JointTrajectory, t: FloatArray) -> FloatArray:
    """Positions (len(t), n) [rad] of `traj` at absolute times `t` [s], as `JointTrajectory.sample`."""
    s = np.clip(np.asarray(t, dtype=np.float64) - traj.t0, 0.0, traj.times[-1])
    if traj.times.size == 1:
        return np.repeat(traj.q[:1], s.size, axis=0)
    i = np.clip(np.searchsorted(traj.times, s, side="right") - 1, 0, traj.times.size - 2)
    h = (traj.times[i + 1] - traj.times[i])[:, None]
    u = (s[:, None] - traj.times[i][:, None]) / h
    q0, q1, v0, v1 = traj.q[i], traj.q[i + 1], traj.dq[i], traj.dq[i + 1]
    return (
        (2 * u**3 - 3 * u**2 + 1) * q0
        + (u**3 - 2 * u**2 + u) * h * v0
        + (-2 * u**3 + 3 * u**2) * q1
        + (u**3 - u**2) * h * v1
    )


_AXES = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}


class BatchKinematics:
    """Forward kinematics of many configurations at once, from a Pinocchio model's joint placements,
    axes and frame placements (revolute and prismatic joints): o_M_j = o_M_parent(j) jointPlacement_j
    M_j(q_j) as 4 x 4 homogeneous transforms. For a revolute joint of axis a (K = [a]x), Rodrigues'
    formula R = I + sin(q) K + (1 - cos(q)) K^2 makes jointPlacement_j M_j(q) = [1, sin q, 1 - cos q]
    . [P, P K', P K'^2] (P the placement, K' = K padded to 4 x 4); a prismatic joint's is
    [1, q, 0] . [P, P T_a, 0], T_a the translation along a. So one product gives every joint's local
    transform at every time, then one batched product per joint runs down the chain. Numpy over the
    batch instead of one Pinocchio call per configuration; the tests check it against Pinocchio."""

    def __init__(self, model: Any) -> None:
        self._parents: list[int] = []
        mats: list[FloatArray] = []  # per joint (3, 16): the three 4 x 4 terms, flattened
        revolute: list[bool] = []
        iq: list[int] = []
        for j in range(1, model.njoints):
            jm = model.joints[j]
            kind = jm.shortname()
            if kind.endswith("Unaligned"):
                axis = np.array(jm.extract().axis, dtype=np.float64)
            elif kind[-1] in _AXES and kind[-2] in "RP":
                axis = np.array(_AXES[kind[-1]])
            else:
                raise PlanningError(f"batch kinematics: joint type {kind} is not supported")
            prismatic = "Prismatic" in kind or kind[-2] == "P"
            pl = np.eye(4)
            pl[:3, :3], pl[:3, 3] = model.jointPlacements[j].rotation, model.jointPlacements[j].translation
            k = np.zeros((4, 4))
            if prismatic:  # d/dq of the translation along the axis; no second-order term
                k[:3, 3] = axis
                terms = [pl, pl @ k, np.zeros((4, 4))]
            else:
                k[:3, :3] = [[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]]
                terms = [pl, pl @ k, pl @ k @ k]
            mats.append(np.stack(terms).reshape(3, 16))
            self._parents.append(int(model.parents[j]))
            revolute.append(not prismatic)
            iq.append(jm.idx_q)
        self._mats = np.stack(mats)  # (J, 3, 16)
        self._iq = np.array(iq)
        self._revolute = np.array(revolute)
        self._model = model
        self._frames: dict[int, tuple[int, FloatArray, FloatArray]] = {}

    def joints(self, qs: FloatArray) -> list[FloatArray]:
        """Placements (T, 4, 4) of every joint in the world (index 0: the universe, None)."""
        qs = np.atleast_2d(qs)
        t = qs.shape[0]
        q = qs[:, self._iq]  # (T, J)
        coef = np.empty((t, q.shape[1], 1, 3))
        coef[..., 0, 0] = 1.0
        coef[..., 0, 1] = np.where(self._revolute, np.sin(q), q)
        coef[..., 0, 2] = np.where(self._revolute, 1.0 - np.cos(q), 0.0)
        local = (coef @ self._mats).reshape(t, -1, 4, 4)  # (T, J, 4, 4): jointPlacement_j M_j(q_j)
        out: list[Any] = [None]
        for i, parent in enumerate(self._parents):
            out.append(local[:, i] if parent == 0 else out[parent] @ local[:, i])
        return out

    def frame(
        self, placements: list[FloatArray], frame_id: int, rotation: bool = False
    ) -> tuple[FloatArray | None, FloatArray]:
        """Rotation (T, 3, 3) (None unless `rotation`) and position (T, 3) of a frame, from the joints'
        placements `joints` returned."""
        j, r_f, p_f = self._frame_placement(frame_id)
        m = placements[j]
        return (m[:, :3, :3] @ r_f if rotation else None), (m @ p_f)[:, :3]

    def _frame_placement(self, frame_id: int) -> tuple[int, FloatArray, FloatArray]:
        """A frame's parent joint and placement in it (rotation, homogeneous translation (x, y, z, 1)),
        read from the model once."""
        if frame_id not in self._frames:
            f = self._model.frames[frame_id]
            self._frames[frame_id] = (
                int(f.parentJoint),
                f.placement.rotation.copy(),
                np.append(f.placement.translation, 1.0),
            )
        return self._frames[frame_id]


class ClearanceCheck:
    """Limits, start state and keep-out zones of a trajectory, as `SafetyLayer.check` judges them."""

    def __init__(self, spec: RobotSpec, config: SafetyConfig | None = None, margin_m: float = 0.003) -> None:
        self.spec = spec
        self.config = config or SafetyConfig()
        self.margin_m = margin_m
        self._model, _, self._racket = pinocchio_model(spec)
        names = [f.name for f in self._model.frames]
        self._frames = [(self._model.getFrameId(n), r) for n, r in ARM_SPHERES if n in names]
        radii = [r for _, r in self._frames]
        for a, b in ((0, 1), (2, 3)):
            if b < len(self._frames):
                radii.append(min(self._frames[a][1], self._frames[b][1]))
        radii += [RIM_RADIUS] * len(RIM_OFFSETS)
        self._radii = np.array(radii) + margin_m
        self._lo = np.array([b.lo for b in self.config.keep_out]).reshape(-1, 3)
        self._hi = np.array([b.hi for b in self.config.keep_out]).reshape(-1, 3)
        self._lo_grown = self._lo[None] - self._radii[:, None, None]  # (N, B, 3)
        self._hi_grown = self._hi[None] + self._radii[:, None, None]
        self._rim = np.array(RIM_OFFSETS)
        self._fk = BatchKinematics(self._model)

    def centres(self, qs: FloatArray) -> FloatArray:
        """Sphere centres (len(qs), N, 3) [m], in the order of `SafetyLayer.spheres`."""
        nf = len(self._frames)
        mids = [(a, b) for a, b in ((0, 1), (2, 3)) if b < nf]
        placements = self._fk.joints(qs)
        links = np.stack([self._fk.frame(placements, fid)[1] for fid, _ in self._frames], axis=1)
        rc, pc = self._fk.frame(placements, self._racket, rotation=True)
        assert rc is not None
        rim = pc[:, None, :] + self._rim @ rc[:, :, :2].transpose(0, 2, 1)  # offsets along the blade axes
        parts = [links] + [0.5 * (links[:, a : a + 1] + links[:, b : b + 1]) for a, b in mids] + [rim]
        return np.concatenate(parts, axis=1)

    def check(self, traj: JointTrajectory, state: JointState | None = None) -> None:
        """Raise `PlanningError` naming the first rule `traj` breaks (see `robots.safety`)."""
        s, c = self.spec, self.config
        if traj.names != s.joint_names:
            raise PlanningError(f"trajectory joints {traj.names} are not the robot's {s.joint_names}")
        # a NaN or an infinity makes the sum non-finite (and would pass every comparison below)
        if not math.isfinite(float(traj.q.sum()) + float(traj.dq.sum()) + float(traj.ddq.sum())):
            raise PlanningError("trajectory has non-finite samples")
        tol, rel = c.position_tolerance, 1.0 + c.limit_tolerance
        for bad, what in (
            (traj.q < s.q_min - tol, "below its lower position limit"),
            (traj.q > s.q_max + tol, "above its upper position limit"),
            (np.abs(traj.dq) > s.dq_max * rel, "over its speed limit"),
            (np.abs(traj.ddq) > s.ddq_max * rel, "over its acceleration limit"),
        ):
            if bad.any():
                i, j = np.argwhere(bad)[0]
                raise PlanningError(f"{s.joint_names[j]} is {what} at t = {traj.times[i]:.3f} s")
        if state is not None:
            if traj.t_end < state.t:
                raise PlanningError("trajectory ends before now")
            q, dq, _ = traj.sample(state.t)
            if np.any(np.abs(q - state.q) > c.start_tolerance_q) or np.any(
                np.abs(dq - state.dq) > c.start_tolerance_dq
            ):
                raise PlanningError("trajectory starts far from the current state")
        t_start = traj.t0 if state is None else max(traj.t0, state.t)
        n = max(2, int(np.ceil((traj.t_end - t_start) / c.collision_check_dt_s)) + 1)
        times = np.linspace(t_start, traj.t_end, n)
        centres = self.centres(sample_many(traj, times))  # (T, N, 3)
        # each sphere (T, N) against each box grown by its radius (N, B), one axis at a time
        inside = np.ones((centres.shape[0], centres.shape[1], self._lo.shape[0]), dtype=bool)
        for ax in range(3):
            x = centres[:, :, ax, None]
            inside &= (x > self._lo_grown[None, :, :, ax]) & (x < self._hi_grown[None, :, :, ax])
        if inside.any():
            k, i, b = np.argwhere(inside)[0]
            raise PlanningError(
                f"keep-out: the arm enters the {c.keep_out[b].name} zone at t = {times[k] - traj.t0:.3f} s "
                f"(point {np.round(centres[k, i], 3).tolist()} m)"
            )
