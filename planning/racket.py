"""Racket state at contact: the blade normal and racket velocity that return the ball to a target.

Two parts:

* `impact` / `racket_for`: a rigid-racket impact model and its inverse, the mirror law.
* `aim`: the flight boundary problem: the outgoing ball velocity that clears the net with a margin
  and lands on the target, under the prediction physics (drag, Magnus, spin decay).

All vectors are in the world frame (DESIGN.md: x toward the opponent, z up), SI units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from prediction.physics import DEFAULT, PhysicsConfig
from prediction.single import flight_constants, rk4_one
from prediction.table import BALL_RADIUS_M, GRAVITY_MPS2, NET_HEIGHT_M
from ttbot.config import check, check_positive, check_range
from ttbot.errors import PlanningError
from ttbot.hermite import hermite

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, kw_only=True)
class RacketModel:
    """Ball-racket impact coefficients and the aim's settings.

    Attributes:
        restitution: normal restitution of ball on rubber [-] (published 0.74-0.78; the MuJoCo racket
            of `robots.mujoco_model` is tuned to 0.76).
        tangential_gain: share of the contact point's slip the rubber's friction removes in one impact
            [-]; 0.4 is the rolling limit of a hollow ball (1 / (1 + m r^2 / I) with I = 2/3 m r^2).
            0.19 is the median measured on the MuJoCo racket (`robots.mujoco_model`, friction 0.5):
            balls shot at the held blade at 2-8 m/s with +-2 m/s tangential speed and +-100 rad/s
            spin (tests/test_planning_racket.py checks the model against such shots).
        friction: Coulomb cap on the tangential impulse, |dv_t| <= mu (1 + e) |v_n| [-].
        net_margin_m: the ball's bottom passes this far above the net's top [m].
        max_out_speed_mps: fastest outgoing ball along x [m/s] (a flatter drive is not asked for).
        aim_tolerance_m: landing error at which the boundary solve stops [m].
        max_iterations: boundary-solve iterations [-].
        flight_dt_s: RK4 step of the outgoing flight [s] (0.1 s: over 300 random returns the landing
            lies within 0.07 mm, the net crossing height within 0.4 mm, of 2 ms steps).
        max_flight_s: longest outgoing flight considered [s].
    """

    restitution: float = 0.76
    tangential_gain: float = 0.19
    friction: float = 0.5
    net_margin_m: float = 0.25
    max_out_speed_mps: float = 12.0
    aim_tolerance_m: float = 0.01
    max_iterations: int = 10
    flight_dt_s: float = 0.1
    max_flight_s: float = 1.5

    def __post_init__(self) -> None:
        check_range(self, "restitution", 0.0, 1.0)
        check_range(self, "tangential_gain", 0.0, 0.4)
        check_range(self, "friction", 0.0, 2.0)
        check_range(self, "net_margin_m", 0.0, 1.0)
        check_positive(self, "max_out_speed_mps", "aim_tolerance_m", "flight_dt_s", "max_flight_s")
        check(self.max_iterations >= 1, self, "max_iterations", ">= 1", self.max_iterations)


Vec = tuple[float, float, float]


def _tangential_change(v_rel: Vec, w: Vec, n: Vec, m: RacketModel, r: float) -> Vec:
    """Friction's change of the tangential velocity [m/s] for a ball moving at `v_rel` [m/s] relative
    to a blade of unit normal `n`, spinning at `w` [rad/s] (plain floats: called in tight loops)."""
    vx, vy, vz = v_rel
    nx, ny, nz = n
    vn = vx * nx + vy * ny + vz * nz
    sx = vx - vn * nx - r * (w[1] * nz - w[2] * ny)  # slip u = v_t - r (w x n)
    sy = vy - vn * ny - r * (w[2] * nx - w[0] * nz)
    sz = vz - vn * nz - r * (w[0] * ny - w[1] * nx)
    sn = sx * nx + sy * ny + sz * nz
    k = -m.tangential_gain
    dx, dy, dz = k * (sx - sn * nx), k * (sy - sn * ny), k * (sz - sn * nz)
    cap = m.friction * (1 + m.restitution) * abs(vn)
    mag = math.sqrt(dx * dx + dy * dy + dz * dz)
    if mag > cap > 0:
        f = cap / mag
        return dx * f, dy * f, dz * f
    return dx, dy, dz


def _vec(a: ArrayLike) -> Vec:
    x, y, z = np.asarray(a, dtype=np.float64).reshape(3).tolist()
    return x, y, z


def impact(
    v_in: FloatArray, w_in: FloatArray, n: FloatArray, v_r: FloatArray, model: RacketModel,
    cfg: PhysicsConfig = DEFAULT,
) -> tuple[FloatArray, FloatArray]:  # fmt: skip
    """Ball velocity [m/s] and spin [rad/s] after meeting a racket of normal `n` moving at `v_r` [m/s].

    Impulse model of a sphere on a moving plane (as the table bounce of `prediction.physics.bounce`,
    in the racket's frame): with v = v_in - v_r and v_n = v . n < 0, the normal part reverses,
    v_n' = -e v_n; the contact point slips at u = v_t - r (w x n), and friction changes the tangential
    velocity by dv_t = -k u (k = `tangential_gain`, capped at mu (1 + e) |v_n|), the spin by
    dw = -(m r / I) (n x dv_t). Then v_out = v_r + v_t + dv_t + v_n' n.
    """
    nx, ny, nz = _vec(n)
    norm = math.sqrt(nx * nx + ny * ny + nz * nz)
    nx, ny, nz = nx / norm, ny / norm, nz / norm
    vi, wi, vr = _vec(v_in), _vec(w_in), _vec(v_r)
    rel = (vi[0] - vr[0], vi[1] - vr[1], vi[2] - vr[2])
    vn = rel[0] * nx + rel[1] * ny + rel[2] * nz
    dx, dy, dz = _tangential_change(rel, wi, (nx, ny, nz), model, cfg.ball_radius_m)
    f = -(1 + model.restitution) * vn  # v_t + dv_t - e v_n n = rel - (1 + e) v_n n + dv_t
    v_out = np.array(
        [vr[0] + rel[0] + f * nx + dx, vr[1] + rel[1] + f * ny + dy, vr[2] + rel[2] + f * nz + dz]
    )
    k = cfg.ball_radius_m * cfg.ball_mass_kg / cfg.ball_inertia_kgm2  # w - k (n x dv_t)
    w_out = np.array(
        [wi[0] - k * (ny * dz - nz * dy), wi[1] - k * (nz * dx - nx * dz), wi[2] - k * (nx * dy - ny * dx)]
    )
    return v_out, w_out


def racket_for(
    v_in: FloatArray, w_in: FloatArray, v_out: FloatArray, model: RacketModel, cfg: PhysicsConfig = DEFAULT,
    iterations: int = 12,
) -> tuple[FloatArray, FloatArray]:  # fmt: skip
    """The mirror law: racket normal `n` and velocity `v_r` [m/s] (along n) that turn (v_in, w_in) into v_out.

    With the racket moving along its normal, v_r = s n, the impact keeps the incoming tangential
    velocity up to friction's dv_t, so v_out - v_in - dv_t(n) is parallel to n (the mirror law;
    without friction n = (v_out - v_in) / |v_out - v_in|), iterated as a fixed point on n (to 1e-10).
    The normal parts give v_out . n = (1 + e) s - e v_in . n, so s = (v_out . n + e v_in . n) / (1 + e).
    """
    vi, vo, w = _vec(v_in), _vec(v_out), _vec(w_in)
    r, e = cfg.ball_radius_m, model.restitution
    dx, dy, dz = vo[0] - vi[0], vo[1] - vi[1], vo[2] - vi[2]
    norm = math.sqrt(dx * dx + dy * dy + dz * dz)
    if norm < 1e-9:
        raise PlanningError(
            "mirror law: outgoing and incoming velocities coincide, no impact turns one into the other"
        )
    nx, ny, nz = dx / norm, dy / norm, dz / norm
    s = 0.0
    for _ in range(iterations):
        s = (vo[0] * nx + vo[1] * ny + vo[2] * nz + e * (vi[0] * nx + vi[1] * ny + vi[2] * nz)) / (1 + e)
        tx, ty, tz = _tangential_change(
            (vi[0] - s * nx, vi[1] - s * ny, vi[2] - s * nz), w, (nx, ny, nz), model, r
        )
        dx, dy, dz = vo[0] - vi[0] - tx, vo[1] - vi[1] - ty, vo[2] - vi[2] - tz
        norm = math.sqrt(dx * dx + dy * dy + dz * dz)
        ux, uy, uz = dx / norm, dy / norm, dz / norm
        done = max(abs(ux - nx), abs(uy - ny), abs(uz - nz)) < 1e-10
        nx, ny, nz = ux, uy, uz
        if done:
            break
    s = (vo[0] * nx + vo[1] * ny + vo[2] * nz + e * (vi[0] * nx + vi[1] * ny + vi[2] * nz)) / (1 + e)
    if (vi[0] - s * nx) * nx + (vi[1] - s * ny) * ny + (vi[2] - s * nz) * nz >= 0:
        raise PlanningError(
            "mirror law: the ball would not move toward the blade (it would be hit from behind)"
        )
    return np.array([nx, ny, nz]), np.array([s * nx, s * ny, s * nz])


class Shot(NamedTuple):
    """An outgoing flight: net crossing height [m] (NaN if it never reaches x = 0), landing (x, y) [m]
    (NaN if it never comes down) and flight time to landing [s]."""

    net_z: float
    landing: FloatArray
    flight_s: float


def _hermite_u(a0: float, a1: float, b0: float, b1: float) -> float:
    """Where in [0, 1] the cubic Hermite curve (`ttbot.hermite.hermite`) of end values a0, a1 and
    end slopes b0, b1 (per unit of u) crosses zero, a0 and a1 of opposite signs (regula falsi)."""
    lo, hi, flo, fhi = 0.0, 1.0, a0, a1
    u = 0.5
    for _ in range(8):
        u = lo - flo * (hi - lo) / (fhi - flo) if fhi != flo else 0.5 * (lo + hi)
        f = hermite(u, 1.0, a0, b0, a1, b1)
        if abs(f) < 1e-9:
            break
        if (f >= 0) == (flo >= 0):
            lo, flo = u, f
        else:
            hi, fhi = u, f
    return u


def _hermite(u: float, h: float, s0: list[float], s1: list[float], axis: int) -> float:
    """Coordinate `axis` at `u` of the cubic Hermite curve between states [p, v, ...] s0 and s1 a time
    `h` [s] apart."""
    return hermite(u, h, s0[axis], s0[axis + 3], s1[axis], s1[axis + 3])


def fly(
    pos: FloatArray, vel: FloatArray, spin: FloatArray, model: RacketModel, cfg: PhysicsConfig,
    horizon_s: float | None = None,
) -> Shot:  # fmt: skip
    """Fly an outgoing ball (no bounce) for up to `horizon_s` [s] (default `max_flight_s`) in RK4 steps
    of `model.flight_dt_s` and report where it first crosses the net plane (x = 0, going up in x) and first
    comes down to z = r, both interpolated between steps by the cubic Hermite curve of the states."""
    dt, r = model.flight_dt_s, cfg.ball_radius_m
    c = flight_constants(cfg)
    s = [*_vec(pos), *_vec(vel), *_vec(spin)]
    net_z, landing, flight = math.nan, np.full(2, np.nan), math.nan
    for i in range(int(math.ceil((horizon_s or model.max_flight_s) / dt - 1e-9))):
        s1 = rk4_one(s, dt, c, cfg.k_spin_decay)
        if math.isnan(net_z) and s[0] < 0 <= s1[0]:
            u = _hermite_u(s[0], s1[0], s[3] * dt, s1[3] * dt)
            net_z = _hermite(u, dt, s, s1, 2)
        if math.isnan(flight) and s[2] >= r > s1[2]:
            u = _hermite_u(s[2] - r, s1[2] - r, s[5] * dt, s1[5] * dt)
            landing = np.array([_hermite(u, dt, s, s1, 0), _hermite(u, dt, s, s1, 1)])
            flight = (i + u) * dt
        if not (math.isnan(net_z) or math.isnan(flight)):
            break
        s = s1
    return Shot(net_z, landing, flight)


def _ballistic(
    p0: FloatArray, aim: FloatArray, z_net: float, vx_max: float, g: float
) -> tuple[FloatArray, bool]:
    """Drag-free velocity from p0 that passes x = 0 at height z_net and lands (z = r) at aim (x, y).

    With a = -x0 (to the net), b = X - x0 (to the target), s = 1 / v_x, T = b s:
    z(T) = r gives v_z = (r - z0 + g T^2 / 2) / T, and z(a s) = z_net gives
    s^2 = 2 (z_net - z0 - (r - z0) a / b) / (g a (b - a)); v_x is capped at `vx_max` (then the ball
    clears the net by more), and v_y = (Y - y0) / T.
    """
    x0, y0, z0 = p0
    a, b = -x0, aim[0] - x0
    r = BALL_RADIUS_M
    s2 = 2 * (z_net - z0 - (r - z0) * a / b) / (g * a * (b - a))
    capped = s2 <= 1.0 / vx_max**2
    s = 1.0 / vx_max if capped else math.sqrt(s2)
    big_t = b * s
    return np.array([1.0 / s, (aim[1] - y0) / big_t, (r - z0 + 0.5 * g * big_t**2) / big_t]), capped


class RacketState(NamedTuple):
    """The racket at contact and the return it gives.

    Attributes:
        normal: blade normal (unit) [-]. velocity: racket velocity [m/s].
        ball_vel_out, ball_spin_out: the ball just after contact [m/s], [rad/s].
        landing: predicted landing (x, y) [m]. net_clearance_m: ball bottom above the net top [m].
        flight_s: outgoing flight time to the landing [s]. iterations: boundary-solve iterations.
        virtual_aim: the drag-free aim (x, y [m], net height [m]) it converged on: `aim`'s warm start.
        jacobian: Broyden's estimate of d(landing, net height) / d(virtual aim), the other warm start.
    """

    normal: FloatArray
    velocity: FloatArray
    ball_vel_out: FloatArray
    ball_spin_out: FloatArray
    landing: FloatArray
    net_clearance_m: float
    flight_s: float
    iterations: int
    virtual_aim: FloatArray
    jacobian: FloatArray


def _broyden(
    virt: FloatArray, res: FloatArray, jac: FloatArray, prev: tuple[FloatArray, FloatArray] | None
) -> tuple[FloatArray, FloatArray, tuple[FloatArray, FloatArray]]:
    """One step of Broyden's method on the virtual aim `virt` with residual `res` there: the
    Jacobian `jac` updated (in place) from the previous (aim, residual) `prev`, then the Newton step.
    Returns the next aim, the Jacobian (I again if it became singular) and (virt, res)."""
    if prev is not None:
        dx, df = virt - prev[0], res - prev[1]
        if float(dx @ dx) > 1e-12:
            jac += np.outer(df - jac @ dx, dx) / float(dx @ dx)
    prev = (virt.copy(), res)
    try:
        step = np.linalg.solve(jac, res)
    except np.linalg.LinAlgError:
        step, jac = res, np.eye(3)
    return virt - step, jac, prev


def aim(
    pos: FloatArray, v_in: FloatArray, w_in: FloatArray, target: FloatArray, model: RacketModel | None = None,
    cfg: PhysicsConfig = DEFAULT, guess: FloatArray | None = None, jacobian: FloatArray | None = None,
) -> RacketState:  # fmt: skip
    """Solve the boundary problem: the racket state at ball centre `pos` [m] that lands the ball on `target`.

    The outgoing velocity passes the net plane (x = 0) with the ball's bottom `net_margin_m` above the
    net and lands on the target (x, y). Solved by shooting on virtual targets: the drag-free solution
    (`_ballistic`) toward a virtual landing point and net height is flown under the full physics
    (drag, Magnus with the outgoing spin of `impact`), and the virtual point is moved by Broyden's
    method on the miss, until the landing error is below `aim_tolerance_m`. `guess` is a previous
    (x, y, z_net) virtual aim and `jacobian` a previous Broyden Jacobian to warm-start from. The
    racket normal and velocity follow from `racket_for`.

    Raises:
        PlanningError: when no velocity lands the ball within tolerance, or the ball would not reach
            the blade's face.
    """
    m = model or RacketModel()
    pos, v_in, w_in = (np.asarray(a, dtype=np.float64) for a in (pos, v_in, w_in))
    target = np.asarray(target, dtype=np.float64)
    if pos[0] >= 0 or target[0] <= 0:
        raise PlanningError(
            f"aim: the hit point ({pos[0]:.2f} m) and the target ({target[0]:.2f} m) must lie on either "
            "side of the net"
        )
    z_net = NET_HEIGHT_M + m.net_margin_m + cfg.ball_radius_m
    virt = np.array([target[0], target[1], z_net]) if guess is None else np.array(guess, dtype=np.float64)
    w_out = np.asarray(w_in, dtype=np.float64)
    shot, prev = None, None
    jac = np.eye(3) if jacobian is None else np.array(jacobian, dtype=np.float64)
    for it in range(1, m.max_iterations + 1):
        v_out, capped = _ballistic(pos, virt[:2], float(virt[2]), m.max_out_speed_mps, GRAVITY_MPS2)
        n, v_r = racket_for(v_in, w_in, v_out, m, cfg)
        _, w_out = impact(v_in, w_in, n, v_r, m, cfg)
        horizon = min(m.max_flight_s, 1.5 * (target[0] - pos[0]) / max(v_out[0], 1e-3) + 0.1)
        shot = fly(pos, v_out, w_out, m, cfg, horizon)
        if not np.all(np.isfinite(shot.landing)) or math.isnan(shot.net_z):
            raise PlanningError(f"aim: the return from {np.round(pos, 3).tolist()} m never lands")
        clearance = shot.net_z - cfg.ball_radius_m - NET_HEIGHT_M
        if float(
            np.linalg.norm(target - shot.landing)
        ) < m.aim_tolerance_m and clearance >= m.net_margin_m - max(0.005, 0.5 * m.aim_tolerance_m):
            return RacketState(
                n, v_r, v_out, w_out, shot.landing, clearance, shot.flight_s, it, virt.copy(), jac.copy()
            )
        # residual F(virtual aim) = (landing - target, net height - wanted); the net row is void when
        # the speed cap decides the arc
        res = np.array(
            [shot.landing[0] - target[0], shot.landing[1] - target[1], 0.0 if capped else shot.net_z - z_net]
        )
        virt, jac, prev = _broyden(virt, res, jac, prev)
    miss = float(np.linalg.norm(target - shot.landing)) if shot else math.nan
    raise PlanningError(
        f"aim: no return lands within {m.aim_tolerance_m} m of the target after {m.max_iterations} "
        f"iterations (last miss {miss:.3f} m)"
    )
