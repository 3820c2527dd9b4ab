"""The single-ball path of `prediction.physics` in plain floats (about 20x faster than numpy at N = 1).

Same equations as the batch functions there (tested equal): `step_one` advances one state
[p, v, w] by one step with the table bounce, `rollout_one` flies it for k steps.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from prediction.coefficients import DEFAULT, PhysicsConfig
from prediction.table import FLOOR_Z_M, HALF_LENGTH_M, HALF_WIDTH_M

FloatArray = NDArray[np.float64]


def _acc1(vx: float, vy: float, vz: float, wx: float, wy: float, wz: float, c: tuple) -> tuple:
    kd, kv, km, g, sat = c
    speed = math.sqrt(vx * vx + vy * vy + vz * vz)
    f = kd * speed + kv
    if sat:  # saturating lift: k_m / (1 + S / S_sat), with sat = r / S_sat
        km = km / (1.0 + sat * math.sqrt(wx * wx + wy * wy + wz * wz) / max(speed, 1e-9))
    return (
        -f * vx + km * (wy * vz - wz * vy),
        -f * vy + km * (wz * vx - wx * vz),
        -f * vz + km * (wx * vy - wy * vx) - g,
    )


def flight_constants(cfg: PhysicsConfig) -> tuple[float, float, float, float, float]:
    """The constants `rk4_one` takes: (k_d, k_v, k_m, g, r / S_sat)."""
    return (
        cfg.k_drag,
        cfg.k_viscous,
        cfg.k_magnus,
        cfg.gravity_mps2,
        cfg.ball_radius_m * cfg.lift_saturation,
    )


def air_acceleration(
    vx: float, vy: float, vz: float, wx: float, wy: float, wz: float, c: tuple
) -> tuple[float, float, float]:
    """Aerodynamic acceleration [m/s^2] of one ball (drag, Stokes drag, Magnus lift; gravity left out) at
    velocity v [m/s] and world-frame spin w [rad/s]; `c` from `flight_constants` (the MuJoCo world applies
    it as a force every step)."""
    ax, ay, az = _acc1(vx, vy, vz, wx, wy, wz, c)
    return ax, ay, az + c[3]


def rk4_one(s: list[float], dt: float, c: tuple, kw: float) -> list[float]:
    """`rk4_step` for one ball in plain floats (the batch-of-one fast path; same equations)."""
    px, py, pz, vx, vy, vz, wx, wy, wz = s
    h = 0.5 * dt
    a1 = _acc1(vx, vy, vz, wx, wy, wz, c)
    f2 = 1 - h * kw
    v2 = (vx + h * a1[0], vy + h * a1[1], vz + h * a1[2])
    a2 = _acc1(*v2, wx * f2, wy * f2, wz * f2, c)
    v3 = (vx + h * a2[0], vy + h * a2[1], vz + h * a2[2])
    a3 = _acc1(*v3, wx * f2, wy * f2, wz * f2, c)
    v4 = (vx + dt * a3[0], vy + dt * a3[1], vz + dt * a3[2])
    f4 = 1 - dt * kw
    a4 = _acc1(*v4, wx * f4, wy * f4, wz * f4, c)
    d6 = dt / 6
    dec = math.exp(-kw * dt)
    return [
        px + d6 * (vx + 2 * v2[0] + 2 * v3[0] + v4[0]),
        py + d6 * (vy + 2 * v2[1] + 2 * v3[1] + v4[1]),
        pz + d6 * (vz + 2 * v2[2] + 2 * v3[2] + v4[2]),
        vx + d6 * (a1[0] + 2 * a2[0] + 2 * a3[0] + a4[0]),
        vy + d6 * (a1[1] + 2 * a2[1] + 2 * a3[1] + a4[1]),
        vz + d6 * (a1[2] + 2 * a2[2] + 2 * a3[2] + a4[2]),
        wx * dec,
        wy * dec,
        wz * dec,
    ]


def step_one(
    s: list[float], dt: float, cfg: PhysicsConfig = DEFAULT, *, bounce_on_table: bool = True, _c: tuple = ()
) -> tuple[list[float], float | None, list[float]]:
    """Advance one ball's state [p, v, w] (9 floats) by `dt` [s], bouncing on the table if it reaches it.

    Returns the new state, the time into the step of the bounce [s] (None if none) and, if it bounced,
    [p at the bounce (3), v before (3), w before (3), v after (3), w after (3)] (else []).
    """
    r = cfg.ball_radius_m
    c = _c or flight_constants(cfg)
    kw = cfg.k_spin_decay
    s1 = rk4_one(s, dt, c, kw)
    if not (bounce_on_table and s[2] >= r and s1[2] < r and s[5] < 0):
        return s1, None, []
    lo, hi, zlo, zhi = 0.0, dt, s[2] - r, s1[2] - r
    st, tau = s1, dt
    for _ in range(3):  # regula falsi on the re-integrated height
        tau = min(max(lo + (hi - lo) * zlo / (zlo - zhi), lo), hi)
        st = rk4_one(s, tau, c, kw)
        if st[2] - r >= 0:
            lo, zlo = tau, st[2] - r
        else:
            hi, zhi = tau, st[2] - r
    if not (abs(st[0]) <= HALF_LENGTH_M and abs(st[1]) <= HALF_WIDTH_M):
        return s1, None, []
    after = [*st[0:3], *bounce_one(st[3:9], cfg)]
    return rk4_one(after, dt - tau, c, kw), tau, [*st, *after[3:9]]


def bounce_one(vw: list[float], cfg: PhysicsConfig) -> list[float]:
    """`bounce` for one ball in plain floats: [v (3), w (3)] before -> after."""
    vx, vy, vz, wx, wy, wz = vw
    r = cfg.ball_radius_m
    e = float(np.interp(abs(vz), cfg.restitution_speeds_mps, cfg.restitution_values))
    ux, uy = vx - r * wy, vy + r * wx  # slip of the contact point: v_t - r (w x e_z)
    slip = math.hypot(ux, uy)
    if slip <= 1e-12:
        return [vx, vy, -e * vz, wx, wy, wz]
    dv = min(cfg.slip_gain * slip, cfg.friction * (1 + e) * abs(vz))
    dvx, dvy = -dv * ux / slip, -dv * uy / slip
    k = cfg.bounce_spin_coupling * r * cfg.ball_mass_kg / cfg.ball_inertia_kgm2
    return [vx + dvx, vy + dvy, -e * vz, wx + k * dvy, wy - k * dvx, wz]  # w - k (e_z x dv)


def rollout_one(
    p: FloatArray,
    v: FloatArray,
    w: FloatArray,
    k: int,
    cfg: PhysicsConfig,
    bounces: bool,
    max_bounces: int,
    stop_at_bounce: bool = False,
    stop_below_x: float = -math.inf,
) -> tuple[FloatArray, ...]:
    """`physics.rollout` for one ball: the fields of a `physics.Rollout` with N = 1, in its order."""
    dt, r = cfg.dt_s, cfg.ball_radius_m
    c = flight_constants(cfg)
    s = [*p.tolist(), *v.tolist(), *w.tolist()]
    out = [s]
    nan = float("nan")
    b_t, b_p, b_vin, b_vout, b_wout, dead_t = nan, [nan] * 3, [nan] * 3, [nan] * 3, [nan] * 3, nan
    n_b = 0
    alive = s[2] > FLOOR_Z_M + r
    for i in range(1, k + 1):
        if not alive:
            out.append(s)
            continue
        t0 = (i - 1) * dt
        s1, tau, vin = step_one(s, dt, cfg, bounce_on_table=bounces and n_b < max_bounces, _c=c)
        if tau is not None:
            if n_b == 0:
                b_t, b_vin, b_vout, b_wout = t0 + tau, vin[3:6], vin[9:12], vin[12:15]
                b_p = vin[0:3]
            n_b += 1
        if s1[2] <= FLOOR_Z_M + r:
            dead_t = t0 + dt
            alive = False
        s = s1
        out.append(s)
        if (stop_at_bounce and n_b) or s[0] < stop_below_x:
            break
    arr = np.array(out)
    return (
        np.arange(len(out), dtype=np.float64) * dt,
        arr[None, :, 0:3],
        arr[None, :, 3:6],
        arr[None, :, 6:9],
        np.array([b_t]),
        np.array([b_p]),
        np.array([b_vin]),
        np.array([b_vout]),
        np.array([b_wout]),
        np.array([dead_t]),
    )
