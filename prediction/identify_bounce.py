"""Parts 2 and 3 of `prediction.identify`: the spin's decay and the table bounce.

Spin decay k_w [1/s]: a table bounce's friction acts in the table's plane, so the spin about the
vertical, w_z, changes in flight only; k_w is the median of ln(w_z before / w_z after) / dt over
consecutive events (`fit_spin_decay`). Table bounce: restitution at knots of the normal impact
speed, the friction's slip gain and Coulomb cap, and the spin's coupling, from each recorded
bounce's state after it (velocity and spin) against the bounce model applied to the state flown
from the event before it (`impacts`, `fit_bounce`; robust least squares, soft-L1 loss).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

from prediction import physics as ph
from prediction.coefficients import PhysicsConfig
from prediction.identify_data import EventFlights
from prediction.identify_flight import landing
from prediction.recorded import Event
from ttbot.errors import InputError

FloatArray = NDArray[np.float64]
RESTITUTION_KNOTS_MPS = (1.5, 2.5, 3.5)


def fit_spin_decay(pairs: Sequence[tuple[Event, Event]], min_spin_radps: float = 50.0) -> float:
    """Spin decay rate k_w [1/s] from w_z across consecutive events (median; 0 when it comes out < 0)."""
    rates = [
        math.log(abs(a.spin[2]) / abs(b.spin[2])) / (b.t - a.t)
        for a, b in pairs
        if abs(a.spin[2]) > min_spin_radps and a.spin[2] * b.spin[2] > 0
    ]
    return max(float(np.median(rates)), 0.0) if rates else 0.0


def _bounce_config(base: PhysicsConfig, x: Sequence[float] | FloatArray) -> PhysicsConfig:
    """x: restitution at the first knot, its drop to each next knot (>= 0: a faster impact is never
    livelier), slip gain, friction, spin coupling."""
    k = len(RESTITUTION_KNOTS_MPS)
    e = np.clip(float(x[0]) - np.concatenate([[0.0], np.cumsum(x[1:k])]), 0.0, 1.0)
    return replace(
        base,
        restitution_speeds_mps=RESTITUTION_KNOTS_MPS,
        restitution_values=tuple(float(v) for v in e),
        slip_gain=float(x[k]),
        friction=float(x[k + 1]),
        bounce_spin_coupling=float(x[k + 2]),
    )


def impacts(flights: EventFlights, cfg: PhysicsConfig) -> tuple[NDArray[np.intp], FloatArray, FloatArray]:
    """For each event flight that comes down: its index, and velocity [m/s] and spin [rad/s] (N, 3)
    just before the table, flown by the model."""
    cr = landing(flights, cfg)
    ok = np.flatnonzero(~np.isnan(cr.t))
    spin_in = flights.spin[ok] * np.exp(-cfg.k_spin_decay * cr.t[ok])[:, None]
    return ok, cr.vel[ok], spin_in


def bounce_residuals(flights: EventFlights, cfg: PhysicsConfig) -> FloatArray:
    """Per recorded bounce: model minus recorded (velocity [m/s] (3), r x spin [m/s] (3)), (N, 6)."""
    ok, v_in, w_in = impacts(flights, cfg)
    v_rec = np.array([flights.after[i].vel for i in ok]).reshape(-1, 3)
    w_rec = np.array([flights.after[i].spin for i in ok]).reshape(-1, 3)
    v_out, w_out = ph.bounce(v_in, w_in, cfg)
    r = cfg.ball_radius_m
    return np.concatenate([v_out - v_rec, r * (w_out - w_rec)], axis=1)


def fit_bounce(flights: EventFlights, base: PhysicsConfig) -> PhysicsConfig:
    """Restitution at the knots, slip gain, friction and spin coupling that best map the flown impacts
    onto the recorded states after the bounces."""
    ok, v_in, w_in = impacts(flights, base)
    if ok.size < 5:
        raise InputError(
            f"identify: {ok.size} recorded bounces with a flight before them; the bounce needs >= 5"
        )
    v_rec = np.array([flights.after[i].vel for i in ok])
    w_rec = np.array([flights.after[i].spin for i in ok])
    r = base.ball_radius_m

    def resid(x: FloatArray) -> FloatArray:
        v_out, w_out = ph.bounce(v_in, w_in, _bounce_config(base, x))
        return np.concatenate([(v_out - v_rec).ravel(), (r * (w_out - w_rec))[:, :2].ravel()])

    k = len(RESTITUTION_KNOTS_MPS)
    x0 = np.array([0.9] + [0.01] * (k - 1) + [0.4, 0.2, 1.0])
    lo, hi = [0.5] + [0.0] * (k - 1) + [0.0, 0.0, 0.0], [1.0] + [0.3] * (k - 1) + [1.0, 1.0, 3.0]
    sol = least_squares(resid, x0, bounds=(lo, hi), loss="soft_l1", f_scale=0.2, diff_step=1e-3)
    return _bounce_config(base, sol.x)
