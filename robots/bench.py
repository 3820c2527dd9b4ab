"""Figures of `ttbot bench robot`: Pinocchio timings, swing tracking in MuJoCo, torque needs, reach.

Each function measures one thing and returns a plain dict (printed by the
command, JSON-ready). Timings are wall-clock on the machine that runs them.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from robots.kinematics import pinocchio_model
from robots.spec import RobotSpec
from robots.swing import swing, typical_swing


def pinocchio_timings(spec: RobotSpec, n: int = 20000, seed: int = 0) -> dict[str, float]:
    """Mean time per call [us] of FK (all frames), the racket Jacobian and RNEA at random states."""
    import pinocchio as pin

    model, data, fid = pinocchio_model(spec)
    rng = np.random.default_rng(seed)
    qs = rng.uniform(spec.q_min, spec.q_max, (n, spec.nq))
    vs = rng.uniform(-spec.dq_max, spec.dq_max, (n, spec.nq))
    out = {}
    for label, call in (
        ("fk_us", lambda i: pin.framesForwardKinematics(model, data, qs[i])),
        ("jacobian_us", lambda i: pin.computeFrameJacobian(model, data, qs[i], fid, pin.LOCAL_WORLD_ALIGNED)),
        ("rnea_us", lambda i: pin.rnea(model, data, qs[i], vs[i], vs[i])),
    ):
        t = time.perf_counter()
        for i in range(n):
            call(i)
        out[label] = (time.perf_counter() - t) / n * 1e6
    return out


def swing_tracking(spec: RobotSpec, world: Any, duration_s: float = 0.3) -> dict[str, Any]:
    """Track `typical_swing` at 1 kHz in a MuJoCo `world` holding the arm of `spec` (one with `model`,
    `data`, `t` [s] and `step()`, as `sim.world.build_world` makes); joint errors [mrad], torques [N m]."""
    from robots.mujoco_driver import MujocoDriver

    drv = MujocoDriver(world.model, world.data, spec)
    drv.set_state(spec.q_ready)
    traj = typical_swing(spec, t0=world.t, duration_s=duration_s)
    drv.send(traj)
    errors, taus = [], []
    wall = time.perf_counter()
    while world.t < traj.t_end:
        taus.append(drv.control())
        world.step()
        errors.append(drv.state().q - traj.sample(world.t)[0])
    wall = time.perf_counter() - wall
    err = np.array(errors)
    return {
        "duration_s": traj.duration,
        "peak_speed_fraction": (np.abs(traj.dq).max(axis=0) / spec.dq_max).round(2).tolist(),
        "rms_error_mrad": (np.sqrt((err**2).mean(axis=0)) * 1e3).round(3).tolist(),
        "max_error_mrad": (np.abs(err).max(axis=0) * 1e3).round(3).tolist(),
        "peak_torque_Nm": np.abs(taus).max(axis=0).round(1).tolist(),
        "saturated_steps": drv.saturated_steps,
        "real_time_factor": traj.duration / wall,
    }


def torque_needs(spec: RobotSpec, swings: int = 200, seed: int = 0) -> dict[str, Any]:
    """Largest RNEA torque [N m] over random limit-speed swings within 0.8 rad of the ready pose."""
    import pinocchio as pin

    model, data, _ = pinocchio_model(spec)
    rng = np.random.default_rng(seed)
    peak = np.zeros(spec.nq)
    for _ in range(swings):
        a = np.clip(spec.q_ready + rng.uniform(-0.8, 0.8, spec.nq), spec.q_min, spec.q_max)
        b = np.clip(spec.q_ready + rng.uniform(-0.8, 0.8, spec.nq), spec.q_min, spec.q_max)
        traj = swing(spec, a, b, rng.uniform(-0.8, 0.8, spec.nq) * spec.dq_max, dt_s=0.005)
        for q, v, acc in zip(traj.q, traj.dq, traj.ddq, strict=True):
            tau = pin.rnea(model, data, q, v, acc) + spec.damping * v
            peak = np.maximum(peak, np.abs(tau))
    return {"peak_torque_Nm": peak.round(1).tolist(), "tau_max_Nm": spec.tau_max.tolist()}


def coverage(
    spec: RobotSpec,
    lo: tuple[float, float, float] = (-1.9, -0.8, 0.0),
    hi: tuple[float, float, float] = (-1.3, 0.8, 0.6),
    cell_m: float = 0.05,
    samples: int = 400000,
    seed: int = 0,
) -> dict[str, Any]:
    """Fraction of `cell_m` cells of the hitting region [m] the racket centre reaches, by sampling
    configurations uniformly within the position limits (a lower bound: unsampled cells count as missed)."""
    import pinocchio as pin

    model, data, fid = pinocchio_model(spec)
    lo_a, hi_a = np.array(lo), np.array(hi)
    shape = tuple(int(v) for v in np.ceil((hi_a - lo_a) / cell_m - 1e-9))
    hit = np.zeros(shape, dtype=bool)
    rng = np.random.default_rng(seed)
    for q in rng.uniform(spec.q_min, spec.q_max, (samples, spec.nq)):
        pin.framesForwardKinematics(model, data, q)
        i = np.floor((data.oMf[fid].translation - lo_a) / cell_m).astype(int)
        if np.all(i >= 0) and np.all(i < shape):
            hit[tuple(i)] = True
    return {"region_lo_m": list(lo), "region_hi_m": list(hi), "cell_m": cell_m, "fraction": float(hit.mean())}
