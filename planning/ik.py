"""Inverse kinematics of the racket at contact and the hit joint velocity, as QPs solved with OSQP.

Both problems are small dense QPs over the joint vector, set up once per robot with a fixed sparsity
pattern, then updated (`OSQP.update(Px=..., q=..., Ax=..., l=..., u=...)`) and warm-started from the
previous solution at each call. Each step first solves the unconstrained problem (one 6 x 6 linear
solve): when that minimiser already meets every constraint it is the QP's solution and OSQP is not
called (most late IK steps and nearly every hit-velocity solve: the bounds are inactive); otherwise
OSQP solves the QP. Kinematics and Jacobians come from `robots.kinematics.ArmKinematics` (Pinocchio,
world frame, `LOCAL_WORLD_ALIGNED`: linear rows J_v, angular rows J_w).

Pose (iterated differential IK, a Gauss-Newton step per QP, e.g. Caron's pink formulation):

    min_dq  w_p |J_v dq - e_p|^2 + w_n |P_z J_w dq - e_n|^2 + mu |dq - N (q_ref - q)|^2 + lam |dq|^2
    s.t.    q_min + m <= q + dq <= q_max - m,   |dq| <= step,
            z_k(q) + J_z,k dq >= h_k              for each point k standing for the arm,

with e_p = p* - p the racket-centre error, e_n = theta (z x n*) / |z x n*| the rotation taking the
blade normal z to n* (angle theta), P_z = I - z z^T (the rotation about the normal is left free:
the posture term mu pulls it toward q_ref, the least motion from the ready pose, within the null
space N = I - J_t^+ J_t of the five task rows J_t = [J_v; (x y)^T J_w], so it never biases the
pose), lam the damping of Sugihara (2011), lam = lam0 + (|e_p|^2 + w_n theta^2) / 2, on the
time-weighted norm |dq|_W^2, W = diag((median dq_max / dq_max)^2) (a slow joint, a rail, moves
least), and h_k the
height the point must keep: its radius above the top of the highest keep-out box under it (the
playing surface over the table, the floor layer elsewhere: `robots.safety.lowest_heights` of the
boxes the IK is given, by default `planning.keep_out.table_keep_out`). The points are the spheres
of `robots.kinematics` on the joint origins and on the blade.

Velocity: min_dq |J_v dq - v*|^2 + w_w |J_w dq|^2 + rho |dq - dq_pref|^2 + lam |dq|^2
s.t. |dq| <= f dq_max and, for points less than `near_table_m` above the table, J_z,k dq >= 0
(they do not move down into it); dq_pref is the approach's mean velocity, so the swing need not
turn back just before contact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from planning.keep_out import table_keep_out
from robots.kinematics import ArmKinematics
from robots.safety import BoxTops, KeepOutBox
from robots.spec import RobotSpec
from ttbot.config import check, check_positive, check_range

FloatArray = NDArray[np.float64]

FAR_ABOVE_M = 0.4  # [m] links this far above their keep-out box get no height row (the final pose checks all)


@dataclass(frozen=True, kw_only=True)
class IKConfig:
    """Settings of the IK and velocity QPs.

    Attributes:
        position_tolerance_m: racket-centre error at which the pose is reached [m].
        normal_tolerance_rad: blade-normal error at which the pose is reached [rad].
        max_iterations: differential-IK steps [-].
        step_rad: largest joint step per iteration [rad].
        joint_margin_rad: kept from every position limit [rad].
        clearance_m: extra height above the keep-out boxes, beyond each point's radius [m].
        posture_weight: mu, pull toward the reference posture [-].
        posture_step_rad: largest null-space posture step per iteration [rad] (keeps its second-order
            effect on the pose small).
        posture_iterations: iterations with the posture term; the rest converge on the pose alone [-]
            (0 for the planner, whose seeds carry the posture: 3 took 0.3 ms more a plan for the same
            feasibility and aim; the hitting region refines its seeds with 3).
        damping: lam, Levenberg-Marquardt damping [-].
        normal_weight: w_n relative to w_p = 1 [m^2/rad^2].
        velocity_fraction: f, share of the speed limits the hit velocity may use [-].
        angular_weight: w_w, penalty on the racket's angular velocity at contact [m^2].
        velocity_tolerance_mps: largest racket-velocity error accepted [m/s].
        preference_weight: pull of the hit velocity toward a preferred joint velocity [m^2/rad^2].
        near_table_m: points this close above the table may not move down [m].
    """

    position_tolerance_m: float = 5e-4
    normal_tolerance_rad: float = 2e-3
    max_iterations: int = 15
    step_rad: float = 0.7
    joint_margin_rad: float = 0.02
    clearance_m: float = 0.01
    posture_weight: float = 1e-2
    posture_step_rad: float = 0.05
    posture_iterations: int = 0
    damping: float = 1e-6
    normal_weight: float = 0.2
    velocity_fraction: float = 0.95
    angular_weight: float = 1e-4
    velocity_tolerance_mps: float = 0.03
    preference_weight: float = 1e-3
    near_table_m: float = 0.03

    def __post_init__(self) -> None:
        check_positive(
            self,
            "position_tolerance_m",
            "normal_tolerance_rad",
            "step_rad",
            "normal_weight",
            "posture_step_rad",
        )
        check_positive(self, "velocity_tolerance_mps")
        check(self.max_iterations >= 1, self, "max_iterations", ">= 1", self.max_iterations)
        check_range(self, "velocity_fraction", 0.05, 1.0)
        for f in ("joint_margin_rad", "clearance_m", "posture_weight", "damping", "angular_weight"):
            check(getattr(self, f) >= 0, self, f, ">= 0", getattr(self, f))


class PoseSolution(NamedTuple):
    """IK result: `q` [rad], whether it `reached` the pose, iterations, final position [m] and normal
    [rad] errors, and the smallest margin to a position limit [rad]."""

    q: FloatArray
    reached: bool
    iterations: int
    position_error_m: float
    normal_error_rad: float
    limit_margin_rad: float


class VelocitySolution(NamedTuple):
    """Hit joint velocity `dq` [rad/s], whether it gives the racket velocity (`ok`), its error [m/s],
    and the largest share of a speed limit used [-]."""

    dq: FloatArray
    ok: bool
    velocity_error_mps: float
    speed_fraction: float


class _QP:
    """An OSQP problem of fixed dense pattern: P (n x n, upper triangle) and A (m x n)."""

    def __init__(self, n: int, m: int) -> None:
        import osqp
        from scipy import sparse

        p_pat = sparse.csc_matrix(np.triu(np.ones((n, n))))
        a_pat = sparse.csc_matrix(np.ones((m, n)))
        self._p_idx = (p_pat.indices, np.repeat(np.arange(n), np.diff(p_pat.indptr)))
        self._a_idx = (a_pat.indices, np.repeat(np.arange(n), np.diff(a_pat.indptr)))
        self.solver = osqp.OSQP()
        self.solver.setup(
            p_pat, np.zeros(n), a_pat, -np.ones(m), np.ones(m), verbose=False, eps_abs=1e-6, eps_rel=1e-6,
            max_iter=400, polishing=False, warm_starting=True,
        )  # fmt: skip
        self.n = n
        self.shortcuts = self.osqp_solves = 0  # solves that needed no iteration, and OSQP's

    def solve(
        self, p: FloatArray, q: FloatArray, a: FloatArray, lo: FloatArray, hi: FloatArray
    ) -> FloatArray | None:
        """The minimiser of x^T p x / 2 + q^T x subject to lo <= a x <= hi (p symmetric positive
        definite): the unconstrained one, -p^-1 q, when it meets every constraint (then it is the QP's
        solution, no iteration needed), else OSQP's, warm-started from its last solution."""
        x: FloatArray = np.linalg.solve(p, -q).astype(np.float64, copy=False)
        r = a @ x
        if bool(np.all(r >= lo - 1e-9)) and bool(np.all(r <= hi + 1e-9)):
            self.shortcuts += 1
            return x
        self.osqp_solves += 1
        self.solver.update(Px=p[self._p_idx], q=q, Ax=a[self._a_idx], l=lo, u=hi)
        res = self.solver.solve(raise_error=False)
        if res.info.status_val not in (1, 2) or res.x is None or not np.all(np.isfinite(res.x)):
            return None  # 1 solved, 2 solved inaccurate
        return np.asarray(res.x, dtype=np.float64)


class _Linearisation(NamedTuple):
    """The kinematics of one configuration, as the QPs use them: racket position [m], rotation and
    6 x n Jacobian; the points standing for the arm (K, 3) [m], their height Jacobians (K, n) (zero
    rows for links far above their keep-out box) and the lowest height each may take (K,) [m]."""

    p: FloatArray
    rot: FloatArray
    jac: FloatArray
    pts: FloatArray
    jz: FloatArray
    low: FloatArray


def _rotation_to(
    z: FloatArray, n: tuple[float, float, float]
) -> tuple[float, float, tuple[float, float, float]]:
    """Angle theta [rad] from the unit vector `z` to the unit vector `n`, sin(theta), and z x n."""
    zx, zy, zz = z.tolist()
    nx, ny, nz = n
    ax, ay, az = zy * nz - zz * ny, zz * nx - zx * nz, zx * ny - zy * nx  # z x n*
    sin_t = math.sqrt(ax * ax + ay * ay + az * az)
    return math.atan2(sin_t, zx * nx + zy * ny + zz * nz), sin_t, (ax, ay, az)


class RacketIK:
    """Racket pose and hit velocity QPs for one robot (see the module docstring).

    Args:
        spec: the robot. config: the QPs' settings.
        keep_out: the boxes whose tops the points keep above (default `table_keep_out()`).
        kinematics: the arm's kinematics (default: its own).
    """

    def __init__(
        self, spec: RobotSpec, config: IKConfig | None = None, keep_out: tuple[KeepOutBox, ...] | None = None,
        kinematics: ArmKinematics | None = None,
    ) -> None:  # fmt: skip
        self.spec = spec
        self.config = config or IKConfig()
        self.keep_out = table_keep_out() if keep_out is None else tuple(keep_out)
        self.kinematics = kinematics or ArmKinematics(spec)
        sp = self.kinematics.spheres
        self._links = sp.frames
        self._rim = sp.rim
        n, k = spec.nq, len(self._links) + len(self._rim)
        self._k = k
        self._pose_qp = _QP(n, n + k)
        self._vel_qp = _QP(n, n + k)
        self._eye = np.eye(n)
        # joints weighted by the time a unit of their motion takes (dq_max relative to the median):
        # among poses reaching the task, the least weighted motion is the quickest to swing to
        w = np.median(spec.dq_max) / spec.dq_max
        self._time_weight = np.diag(w * w)
        # `robots.safety.lowest_heights` of the points, their radii fixed
        self._lowest = BoxTops(self.keep_out, sp.radii[sp.on_frames_and_blade])
        self._a = np.vstack([self._eye, np.zeros((k, n))])  # constraint matrix [I; J_z], rows reused
        self._eye5e9, self._inf_k = 1e-9 * np.eye(5), np.full(k, np.inf)

    def racket_pose(self, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Racket-centre position [m] and rotation (columns: blade axes, normal) at `q`."""
        return self.kinematics.racket_pose(q)

    def _kinematics(self, q: FloatArray) -> _Linearisation:
        """The racket's and the points' kinematics at `q` (see `_Linearisation`)."""
        kin = self.kinematics
        kin.update(q)
        p, rot = kin.placement(kin.racket)
        jac = kin.jacobian(kin.racket)
        nl = len(self._links)
        pts = np.empty((self._k, 3))
        jz = np.zeros((self._k, self.spec.nq))
        for i, fid in enumerate(self._links):
            pts[i] = kin.position(fid)
        off = self._rim[:, :1] * rot[:, 0] + self._rim[:, 1:] * rot[:, 1]
        pts[nl:] = p + off
        jz[nl:] = jac[2] + off[:, 1:2] * jac[3] - off[:, 0:1] * jac[4]  # z of v + w x off
        low = self._lowest(pts) + self.config.clearance_m
        for i, fid in enumerate(self._links):
            if (
                pts[i, 2] - low[i] < FAR_ABOVE_M
            ):  # a link far above its keep-out box cannot reach it in one step
                jz[i] = kin.jacobian(fid)[2]
        return _Linearisation(p, rot, jac, pts, jz, low)

    def solve_pose(
        self, position: FloatArray, normal: FloatArray, q_seed: FloatArray, q_ref: FloatArray | None = None
    ) -> PoseSolution:
        """Joint positions [rad] putting the racket centre at `position` [m] with blade normal `normal`.

        Iterates the pose QP from `q_seed`; `q_ref` (default the ready pose) is the posture the free
        rotation about the normal is pulled toward.
        """
        c, s = self.config, self.spec
        tol_p, tol_n = c.position_tolerance_m, c.normal_tolerance_rad
        target = np.asarray(position, dtype=np.float64)
        n_star = np.asarray(normal, dtype=np.float64) / np.linalg.norm(normal)
        lo_q, hi_q = s.q_min + c.joint_margin_rad, s.q_max - c.joint_margin_rad
        q = np.clip(np.asarray(q_seed, dtype=np.float64), lo_q, hi_q)
        ref = s.q_ready if q_ref is None else np.asarray(q_ref, dtype=np.float64)
        ep_norm, theta = math.inf, math.inf
        history: list[float] = []
        it = 0
        nx, ny, nz = n_star.tolist()
        for it in range(1, c.max_iterations + 1):
            lin = self._kinematics(q)
            ep = target - lin.p
            theta, sin_t, axis = _rotation_to(lin.rot[:, 2], (nx, ny, nz))
            ep_norm = math.sqrt(float(ep @ ep))
            if ep_norm < tol_p and theta < tol_n:
                break
            # a Gauss-Newton step (past the posture steps) at least halves the error in two; when it
            # does not, the linearised constraints keep the pose out of reach (the steps oscillate)
            err = ep_norm / tol_p + theta / tol_n
            if it > c.posture_iterations + 2 and err > 0.5 * history[-2]:
                break
            history.append(err)
            dq = self._pose_step(q, ref, lin, ep, ep_norm, theta, sin_t, axis, it <= c.posture_iterations)
            if dq is None:
                break
            q = np.minimum(np.maximum(q + dq, lo_q), hi_q)
        reached = ep_norm < tol_p and theta < tol_n
        if reached:  # the loop stopped at the kinematics of this q: every point keeps its height
            reached = bool(np.all(lin.pts[:, 2] >= lin.low - c.clearance_m - 1e-9))
        margin = float(np.min(np.minimum(q - s.q_min, s.q_max - q)))
        return PoseSolution(q, reached, it, ep_norm, theta, margin)

    def _pose_step(
        self, q: FloatArray, ref: FloatArray, lin: _Linearisation, ep: FloatArray, ep_norm: float,
        theta: float, sin_t: float, axis: tuple[float, float, float], posture: bool,
    ) -> FloatArray | None:  # fmt: skip
        """One pose QP (the module docstring) at `q`: the joint step [rad], None if OSQP fails. `ep` is
        the position error [m] and `ep_norm` its norm, theta, sin(theta) and `axis` (z x n*) the
        normal's error; `posture`: with the null-space pull toward `ref`."""
        c, s = self.config, self.spec
        jac, z = lin.jac, lin.rot[:, 2]
        w_n = math.sqrt(c.normal_weight)
        f = w_n * theta / sin_t if sin_t > 1e-12 else 0.0
        err_t = np.empty(6)  # e_p, then sqrt(w_n) e_n
        err_t[:3], err_t[3:] = ep, (axis[0] * f, axis[1] * f, axis[2] * f)
        task = np.empty((6, s.nq))  # rows J_v, then sqrt(w_n) P_z J_w
        task[:3] = jac[:3]
        task[3:] = w_n * (jac[3:] - np.outer(z, z @ jac[3:]))
        # Sugihara's (2011) Levenberg-Marquardt damping: the squared error plus a floor
        lam = c.damping + 0.5 * (ep_norm**2 + c.normal_weight * theta**2)
        hess = task.T @ task + lam * self._time_weight
        grad = -(task.T @ err_t)
        # the posture pull acts in the task's null space (J N = 0), so it does not bias the pose
        if posture:  # then converge on the pose alone
            jt = np.vstack([jac[:3], lin.rot[:, :2].T @ jac[3:]])
            g = ref - q
            d_post = g - jt.T @ np.linalg.solve(jt @ jt.T + self._eye5e9, jt @ g)
            d_post *= min(1.0, c.posture_step_rad / max(float(np.max(np.abs(d_post))), 1e-12))
            hess += c.posture_weight * self._eye
            grad -= c.posture_weight * d_post
        a = self._a
        a[s.nq :] = lin.jz
        low = np.where(lin.jz.any(axis=1), lin.low - lin.pts[:, 2], -np.inf)
        lo_q, hi_q = s.q_min + c.joint_margin_rad, s.q_max - c.joint_margin_rad
        lo = np.concatenate([np.maximum(lo_q - q, -c.step_rad), low])
        hi = np.concatenate([np.minimum(hi_q - q, c.step_rad), self._inf_k])
        return self._pose_qp.solve(2 * hess, 2 * grad, a, lo, np.maximum(hi, lo))

    def solve_velocity(
        self, q: FloatArray, velocity: FloatArray, dq_pref: FloatArray | None = None
    ) -> VelocitySolution:
        """Joint velocities [rad/s] at `q` giving the racket centre the linear velocity `velocity` [m/s]
        with little angular velocity, within the speed limits (see the module docstring); among those,
        the closest to `dq_pref` [rad/s] (e.g. the approach's mean velocity, so that the swing need not
        turn back before the hit) with weight `preference_weight`."""
        c, s = self.config, self.spec
        v_star = np.asarray(velocity, dtype=np.float64)
        _, _, jac, pts, jz, low_z = self._kinematics(np.asarray(q, dtype=np.float64))
        jv, jw = jac[:3], jac[3:]
        pref = np.zeros(s.nq) if dq_pref is None else np.asarray(dq_pref, dtype=np.float64)
        w_pref = 0.0 if dq_pref is None else c.preference_weight
        hess = jv.T @ jv + c.angular_weight * (jw.T @ jw) + c.damping * self._eye + w_pref * self._time_weight
        grad = -(jv.T @ v_star) - w_pref * (self._time_weight @ pref)
        lim = c.velocity_fraction * s.dq_max
        near = pts[:, 2] < low_z - c.clearance_m + c.near_table_m
        a = self._a
        a[s.nq :] = jz
        lo = np.concatenate([-lim, np.where(near & jz.any(axis=1), 0.0, -np.inf)])
        hi = np.concatenate([lim, np.full(self._k, np.inf)])
        dq = self._vel_qp.solve(2 * hess, 2 * grad, a, lo, hi)
        if dq is None:
            return VelocitySolution(np.zeros(s.nq), False, math.inf, math.inf)
        dq = np.clip(dq, -lim, lim)
        err = float(np.linalg.norm(jv @ dq - v_star))
        return VelocitySolution(
            dq, err <= c.velocity_tolerance_mps, err, float(np.max(np.abs(dq) / s.dq_max))
        )
