"""Ball flight and table bounce physics, integrated with fixed-step RK4, vectorised over a batch.

Flight (world frame, SI):

    dp/dt = v
    dv/dt = -g e_z - k_d |v| v - k_v v + k(S) (w x v)
    dw/dt = -k_w w

with k_d = C_D rho pi r^2 / (2 m) (quadratic drag), k_v = 6 pi mu r / m (Stokes drag) and the
Magnus lift of a lift coefficient that rises with the spin ratio S = r |w| / |v| and saturates,

    C_L(S) = c S / (1 + c S / C_max),   lift force 1/2 rho pi r^2 C_L |v|^2 (w x v) / (|w| |v|),

i.e. k(S) = k_m / (1 + S c / C_max) with k_m = rho pi r^3 c / (2 m): a linear Magnus term k_m (w x v)
is the special case C_max = inf. The spin decays at the rate k_w. The coefficients are identified
from recorded flights (`prediction.identify`, `ttbot identify`); the shipped ones and their card are
in prediction/models/. Published ranges as a sanity check: C_D 0.40-0.55 (Nakashima et al. 2010;
Sony AI's physics code uses 0.5), C_L 0.1-0.3 at the spin ratios of play.

Topspin on a ball flying toward the robot (-x) is w_y < 0; the Magnus force w x v then points down.

Table bounce: see `bounce`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from prediction.coefficients import DEFAULT, PhysicsConfig
from prediction.single import rollout_one, step_one
from prediction.table import (
    FLOOR_Z_M,
    HALF_LENGTH_M,
    HALF_WIDTH_M,
)
from ttbot.errors import PredictionError

FloatArray = NDArray[np.float64]
__all__ = [
    "DEFAULT",
    "PhysicsConfig",
    "Rollout",
    "TableCrossing",
    "acceleration",
    "bounce",
    "cross",
    "first_bounce",
    "fly_until_table",
    "restitution",
    "rk4_step",
    "rollout",
    "step_one",
]


def _as_batch(a: ArrayLike, name: str) -> FloatArray:
    arr = np.asarray(a, dtype=np.float64)
    if arr.shape == (3,):
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise PredictionError(f"{name} must have shape (3,) or (N, 3), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise PredictionError(f"{name} must be finite, got {arr}")
    return arr


def cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """Row-wise cross product of (N, 3) arrays (np.cross is slow on small batches)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def acceleration(vel: FloatArray, spin: FloatArray, cfg: PhysicsConfig = DEFAULT) -> FloatArray:
    """Linear acceleration [m/s^2] of balls with velocity `vel` [m/s] and spin `spin` [rad/s], (N, 3)."""
    speed = np.sqrt(np.einsum("ij,ij->i", vel, vel))[:, None]
    gain = cfg.k_magnus
    if cfg.lift_saturation:
        spin_ratio = cfg.ball_radius_m * np.sqrt(np.einsum("ij,ij->i", spin, spin))[:, None]
        gain = cfg.k_magnus / (1.0 + cfg.lift_saturation * spin_ratio / np.maximum(speed, 1e-9))
    acc = -(cfg.k_drag * speed + cfg.k_viscous) * vel + gain * cross(spin, vel)
    acc[:, 2] -= cfg.gravity_mps2
    return acc


def rk4_step(
    pos: FloatArray, vel: FloatArray, spin: FloatArray, dt: FloatArray | float, cfg: PhysicsConfig = DEFAULT
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """One classical Runge-Kutta step of the flight ODE; `dt` [s] scalar or (N, 1)."""
    kw = cfg.k_spin_decay
    a1 = acceleration(vel, spin, cfg)
    v2 = vel + 0.5 * dt * a1
    s2 = spin * (1 - 0.5 * dt * kw)
    a2 = acceleration(v2, s2, cfg)
    v3 = vel + 0.5 * dt * a2
    a3 = acceleration(v3, s2, cfg)
    v4 = vel + dt * a3
    s4 = spin * (1 - dt * kw)
    a4 = acceleration(v4, s4, cfg)
    new_pos = pos + dt / 6 * (vel + 2 * v2 + 2 * v3 + v4)
    new_vel = vel + dt / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
    return new_pos, new_vel, spin * np.exp(-kw * dt)


def restitution(impact_speed: FloatArray, cfg: PhysicsConfig = DEFAULT) -> FloatArray:
    """Normal restitution e [-] at normal impact speeds [m/s] (piecewise linear, clamped at the ends)."""
    return np.interp(impact_speed, cfg.restitution_speeds_mps, cfg.restitution_values)


def bounce(vel: FloatArray, spin: FloatArray, cfg: PhysicsConfig = DEFAULT) -> tuple[FloatArray, FloatArray]:
    """Velocity [m/s] and spin [rad/s] just after a table bounce, from those just before, (N, 3).

    Impulse model of a sphere on a horizontal plane (Garwin 1969; Nakashima et al. 2010):
    normal impulse J_n = m (1 + e) |v_z|; the contact point slips at u = v_t - r (w x e_z); friction
    gives a tangential impulse J_t = -m min(s |u|, mu (1 + e) |v_z|) u/|u| (s = `slip_gain`: a ball that
    grips loses the share s of its slip, 0.4 for a rigid hollow ball that ends the bounce rolling;
    Coulomb's mu caps it for a ball that slides throughout), so that
    v_t' = v_t + J_t / m and w' = w - c r (e_z x J_t) / I (c = `bounce_spin_coupling`, 1 for a rigid ball).
    """
    r, m, inertia = cfg.ball_radius_m, cfg.ball_mass_kg, cfg.ball_inertia_kgm2
    vz = vel[:, 2]
    e = restitution(np.abs(vz), cfg)
    ez = np.array([0.0, 0.0, 1.0])
    slip = vel.copy()
    slip[:, 2] = 0.0
    slip -= r * cross(spin, ez[None])
    slip_speed = np.linalg.norm(slip, axis=1)
    dv_mag = np.minimum(cfg.slip_gain * slip_speed, cfg.friction * (1 + e) * np.abs(vz))
    with np.errstate(invalid="ignore", divide="ignore"):
        direction = np.where(slip_speed[:, None] > 1e-12, slip / slip_speed[:, None], 0.0)
    dv = -dv_mag[:, None] * direction
    new_vel = vel + dv
    new_vel[:, 2] = -e * vz
    new_spin = spin - (cfg.bounce_spin_coupling * r * m / inertia) * cross(ez[None], dv)
    return new_vel, new_spin


class Rollout(NamedTuple):
    """A batch of predicted flights.

    Attributes:
        times: sample times since the start [s], (K,).
        pos, vel, spin: (N, K, 3) [m], [m/s], [rad/s]; after a ball is dead its last state is repeated.
        bounce_t: first table bounce time since the start [s], (N,), NaN if none.
        bounce_pos: ball centre at that bounce [m], (N, 3), NaN if none.
        bounce_vel_in, bounce_vel_out: velocity [m/s] just before / after it, (N, 3), NaN if none.
        bounce_spin_out: spin [rad/s] just after it, (N, 3), NaN if none.
        dead_t: time the ball reached the floor [s], (N,), NaN if not within the horizon.
    """

    times: FloatArray
    pos: FloatArray
    vel: FloatArray
    spin: FloatArray
    bounce_t: FloatArray
    bounce_pos: FloatArray
    bounce_vel_in: FloatArray
    bounce_vel_out: FloatArray
    bounce_spin_out: FloatArray
    dead_t: FloatArray


def _over_table(pos: FloatArray) -> NDArray[np.bool_]:
    return (np.abs(pos[:, 0]) <= HALF_LENGTH_M) & (np.abs(pos[:, 1]) <= HALF_WIDTH_M)


def rollout(
    pos: ArrayLike,
    vel: ArrayLike,
    spin: ArrayLike,
    *,
    duration_s: float,
    cfg: PhysicsConfig = DEFAULT,
    bounces: bool = True,
    max_bounces: int = 1,
    stop_at_bounce: bool = False,
    stop_below_x: float = -math.inf,
) -> Rollout:
    """Fly a batch of balls forward for `duration_s` [s], bouncing on the table.

    Each RK4 step that carries a ball's bottom through the table surface (centre at z = r, over
    the table, moving down) is split at the crossing (found by two secant refinements on a
    re-integrated partial step); `bounce` is applied there and the rest of the step is flown.
    A ball stops (its state is held) when its centre falls to the floor. The net is not modelled.

    Args:
        pos, vel, spin: initial states, (3,) or (N, 3) [m], [m/s], [rad/s].
        duration_s: horizon [s]; samples every `cfg.dt_s`.
        cfg: coefficients.
        bounces: apply table bounces (False: fly through the table, e.g. for the racket's outgoing
            ball when only the crossing of the surface is wanted).
        max_bounces: table bounces applied per ball; later crossings fly through.
        stop_at_bounce: for a single ball, end the rollout at the sample after its first bounce
            (the returned arrays are then shorter).
        stop_below_x: for a single ball, end the rollout at the first sample with x below this [m]
            (a ball past the robot's hitting region needs no more prediction).
    """
    p, v, w = _initial_states(pos, vel, spin, duration_s)
    n, dt, r = p.shape[0], cfg.dt_s, cfg.ball_radius_m
    k = int(math.ceil(duration_s / dt - 1e-9))
    if n == 1:
        return Rollout(
            *rollout_one(p[0], v[0], w[0], k, cfg, bounces, max_bounces, stop_at_bounce, stop_below_x)
        )
    out_p, out_v, out_w = (np.empty((n, k + 1, 3)) for _ in range(3))
    out_p[:, 0], out_v[:, 0], out_w[:, 0] = p, v, w
    met = _Bounces(n)
    dead_t = np.full(n, np.nan)
    alive = p[:, 2] > FLOOR_Z_M + r
    for i in range(1, k + 1):
        t0 = (i - 1) * dt
        p1, v1, w1 = rk4_step(p, v, w, dt, cfg)
        hit = alive & (p[:, 2] >= r) & (p1[:, 2] < r) & (v[:, 2] < 0) & (met.count < max_bounces) & bounces
        if np.any(hit):
            _bounce_within_step(np.flatnonzero(hit), t0, (p, v, w), (p1, v1, w1), met, cfg)
        floor = alive & (p1[:, 2] <= FLOOR_Z_M + r)
        dead_t[floor] = t0 + dt
        keep = ~alive
        p1[keep], v1[keep], w1[keep] = p[keep], v[keep], w[keep]
        alive = alive & ~floor
        p, v, w = p1, v1, w1
        out_p[:, i], out_v[:, i], out_w[:, i] = p, v, w
    times = np.arange(k + 1, dtype=np.float64) * dt
    return Rollout(times, out_p, out_v, out_w, met.t, met.pos, met.vel_in, met.vel_out, met.spin_out, dead_t)


def _initial_states(
    pos: ArrayLike, vel: ArrayLike, spin: ArrayLike, duration_s: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """`rollout`'s initial states as (N, 3) batches [m], [m/s], [rad/s], checked with its horizon."""
    p, v, w = _as_batch(pos, "pos"), _as_batch(vel, "vel"), _as_batch(spin, "spin")
    if not (p.shape == v.shape == w.shape):
        raise PredictionError(f"pos, vel, spin must have equal shapes, got {p.shape}, {v.shape}, {w.shape}")
    if not (math.isfinite(duration_s) and duration_s > 0):
        raise PredictionError(f"duration_s must be finite and > 0, got {duration_s}")
    return p, v, w


class _Bounces:
    """The table bounces a batch of N balls has made so far in a rollout: how many (N,), and the first
    one's time since the start [s] (N,), centre [m], velocity just before and after it [m/s] and spin
    just after it [rad/s] (N, 3), NaN until it happens."""

    def __init__(self, n: int) -> None:
        self.count = np.zeros(n, dtype=int)
        self.t = np.full(n, np.nan)
        self.pos, self.vel_in, self.vel_out, self.spin_out = (np.full((n, 3), np.nan) for _ in range(4))


def _bounce_within_step(
    idx: NDArray[np.intp],
    t0: float,
    start: tuple[FloatArray, FloatArray, FloatArray],
    end: tuple[FloatArray, FloatArray, FloatArray],
    met: _Bounces,
    cfg: PhysicsConfig,
) -> None:
    """Split the step from `t0` [s] of the balls `idx`, whose bottoms pass down through the table's
    plane in it, at the crossing (`_crossing`): where that lies over the table, `bounce` is applied
    there (counted in `met`, recorded if it is the ball's first) and the rest of the step flown,
    into the states at the step's end `end` (pos, vel, spin (N, 3), changed in place) from those at
    its start `start`."""
    p, v, w = start
    p1, v1, w1 = end
    tau, pt, vt, wt = _crossing(p[idx], v[idx], w[idx], p1[idx, 2], cfg)
    on = _over_table(pt)
    sel = idx[on]
    if not sel.size:
        return
    vb, wb = bounce(vt[on], wt[on], cfg)
    first = met.count[sel] == 0
    met.t[sel[first]] = t0 + tau[on][first]
    met.pos[sel[first]] = pt[on][first]
    met.vel_in[sel[first]] = vt[on][first]
    met.vel_out[sel[first]] = vb[first]
    met.spin_out[sel[first]] = wb[first]
    rest = (cfg.dt_s - tau[on])[:, None]
    p1[sel], v1[sel], w1[sel] = rk4_step(pt[on], vb, wb, rest, cfg)
    met.count[sel] += 1


def _crossing(
    pos: FloatArray, vel: FloatArray, spin: FloatArray, z_end: FloatArray, cfg: PhysicsConfig
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Where balls at `pos`, `vel`, `spin` (M, 3), whose centres fall below z = r by the end of one step
    (to `z_end` [m] (M,)), cross it: the time into the step [s] (M,) and the state there, by three
    secant (regula falsi) refinements on the re-integrated height."""
    dt, r = cfg.dt_s, cfg.ball_radius_m
    lo, hi = np.zeros(len(pos)), np.full(len(pos), dt)
    zlo, zhi = pos[:, 2] - r, z_end - r
    for _ in range(3):  # secant / regula falsi on the re-integrated height
        tau = np.clip(lo + (hi - lo) * zlo / (zlo - zhi), lo, hi)
        pt, vt, wt = rk4_step(pos, vel, spin, tau[:, None], cfg)
        above = pt[:, 2] - r >= 0
        lo, zlo = np.where(above, tau, lo), np.where(above, pt[:, 2] - r, zlo)
        hi, zhi = np.where(above, hi, tau), np.where(above, zhi, pt[:, 2] - r)
    return tau, pt, vt, wt


def first_bounce(
    pos: ArrayLike, vel: ArrayLike, spin: ArrayLike, *, max_time_s: float = 2.0, cfg: PhysicsConfig = DEFAULT
) -> tuple[FloatArray, FloatArray]:
    """First table bounce of each ball: time since the state [s] (N,), centre [m] (N, 3); NaN if none."""
    roll = rollout(pos, vel, spin, duration_s=max_time_s, cfg=cfg)
    return roll.bounce_t, roll.bounce_pos


class TableCrossing(NamedTuple):
    """Where balls come down to the height of the table surface.

    Attributes:
        t: time since the given state [s], (N,), NaN if the ball never comes down within the horizon.
        pos: ball centre there [m], (N, 3) (z = r).
        vel: velocity there [m/s], (N, 3).
        on_table: whether the point lies over the playing surface, (N,).
    """

    t: FloatArray
    pos: FloatArray
    vel: FloatArray
    on_table: NDArray[np.bool_]


def fly_until_table(
    pos: ArrayLike, vel: ArrayLike, spin: ArrayLike, *, max_time_s: float = 2.0, cfg: PhysicsConfig = DEFAULT
) -> TableCrossing:
    """Fly balls (e.g. the outgoing ball after racket contact) until their bottom reaches the table's height.

    Returns the first downward crossing of z = r (the ball resting on the surface plane), whether or not
    it is over the table; with `on_table` telling which. Used to aim a return at the opponent's half.
    """
    roll = rollout(pos, vel, spin, duration_s=max_time_s, cfg=cfg, bounces=False)
    r = cfg.ball_radius_m
    z = roll.pos[:, :, 2] - r
    n = z.shape[0]
    t, p_out, v_out = np.full(n, np.nan), np.full((n, 3), np.nan), np.full((n, 3), np.nan)
    down = (z[:, :-1] >= 0) & (z[:, 1:] < 0)
    for b in np.flatnonzero(down.any(axis=1)):
        j = int(np.argmax(down[b]))
        # refine inside the step by one exact RK4 sub-step from sample j
        z0, z1 = z[b, j], z[b, j + 1]
        tau = cfg.dt_s * z0 / (z0 - z1)
        for _ in range(2):
            pt, vt, _ = rk4_step(roll.pos[b, j][None], roll.vel[b, j][None], roll.spin[b, j][None], tau, cfg)
            tau = float(np.clip(tau - (pt[0, 2] - r) / min(vt[0, 2], -1e-6), 0.0, cfg.dt_s))
        pt, vt, _ = rk4_step(roll.pos[b, j][None], roll.vel[b, j][None], roll.spin[b, j][None], tau, cfg)
        t[b], p_out[b], v_out[b] = roll.times[j] + tau, pt[0], vt[0]
    on = np.zeros(n, dtype=bool)
    ok = ~np.isnan(t)
    on[ok] = _over_table(p_out[ok])
    return TableCrossing(t, p_out, v_out, on)
