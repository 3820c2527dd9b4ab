"""Part 1 of `prediction.identify`: the flight's drag and lift curve.

Drag C_D and the lift curve C_L(S) = c S / (1 + c S / C_max) (`prediction.physics`), by robust
nonlinear least squares (scipy's `least_squares`, soft-L1 loss), from (a) event flights: the state
after a shot or bounce flown to the table (`landing`), against where the ball next bounced [m, xy];
and (b) track segments: each free flight, its own initial position and velocity fitted inside
(variable projection, `TrackFit`: a batched Gauss-Newton per flight for every trial of the
coefficients), against the recorded positions [m]. Also the event flights' checks: where the model
lands them (`landing_errors`), how far over the net it flies them (`net_clearance`), and the lag at
which their velocities were measured (`lagged`, `fit_flight_and_lag`).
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
from prediction.identify_data import EventFlights, Segment
from prediction.table import NET_HEIGHT_M
from ttbot.errors import InputError

FloatArray = NDArray[np.float64]
EVENT_SCALE_M = 0.05  # typical bounce-point residual of one event flight [m]
TRACK_SCALE_M = 0.004  # typical position residual of one track sample [m]


def landing(flights: EventFlights, cfg: PhysicsConfig) -> ph.TableCrossing:
    """Where the model flies each event flight down to the table's height."""
    return ph.fly_until_table(flights.pos, flights.vel, flights.spin, max_time_s=2.0, cfg=cfg)


def net_clearance(flights: EventFlights, cfg: PhysicsConfig) -> FloatArray:
    """How far [m] (N,) the model flies each event flight's ball above the net: the centre's height at
    the net's plane (x = 0, linearly interpolated between samples) less the net's top and the ball's
    radius; NaN for a flight whose event and recorded bounce lie on the same half (it never crosses).
    Every recorded ball that crossed went over: a negative value is a flight the model puts in the net.
    """
    out = np.full(len(flights), np.nan)
    crossing = np.sign(flights.pos[:, 0]) != np.sign(flights.bounce_pos[:, 0])
    if not crossing.any():
        return out
    f = flights.subset(crossing)
    horizon = float(np.max(f.dt)) + 0.1
    roll = ph.rollout(f.pos, f.vel, f.spin, duration_s=horizon, cfg=cfg, bounces=False)
    x, z = roll.pos[:, :, 0], roll.pos[:, :, 2]
    side = np.sign(f.pos[:, 0])[:, None]
    past = side * x <= 0  # on the other side of the net's plane
    for row, b in enumerate(np.flatnonzero(crossing)):
        j = int(np.argmax(past[row]))
        if not past[row, j] or j == 0:
            continue
        frac = x[row, j - 1] / (x[row, j - 1] - x[row, j])
        out[b] = z[row, j - 1] + frac * (z[row, j] - z[row, j - 1]) - NET_HEIGHT_M - cfg.ball_radius_m
    return out


def landing_errors(flights: EventFlights, cfg: PhysicsConfig) -> FloatArray:
    """xy distance [m] (N,) from the model's landing to the recorded bounce (NaN: never comes down)."""
    if len(flights) == 0:
        return np.zeros(0)
    cr = landing(flights, cfg)
    return np.linalg.norm(cr.pos[:, :2] - flights.bounce_pos[:, :2], axis=1)


class TrackFit:
    """Per-segment initial states fitted by batched Gauss-Newton for given coefficients.

    Every call starts from the same quadratic fit of each segment's first samples, so the residuals are
    a function of the coefficients alone (what the outer least squares differentiates); three
    iterations from there converge to well under a micrometre on the shared data's tracks.
    """

    def __init__(self, segments: Sequence[Segment], dt_s: float = 0.004) -> None:
        self.segments = list(segments)
        self.dt_s = dt_s
        self.duration = max((float(s.t[-1]) for s in self.segments), default=0.0) + 2 * dt_s
        self.start = np.array([self._initial(s) for s in self.segments]).reshape(-1, 6)
        self.spin = np.array([s.spin for s in self.segments]).reshape(-1, 3)

    @staticmethod
    def _initial(s: Segment) -> FloatArray:
        k = min(len(s.t), 8)
        coef = np.polyfit(s.t[:k], s.pos[:k], 2)
        return np.concatenate([coef[2], coef[1]])

    def _positions(self, states: FloatArray, spin: FloatArray, cfg: PhysicsConfig) -> list[FloatArray]:
        """Model positions at each segment's times, for states (S*M, 6) with M copies per segment."""
        roll = ph.rollout(
            states[:, :3], states[:, 3:], spin, duration_s=self.duration, cfg=replace(cfg, dt_s=self.dt_s),
            bounces=False,
        )  # fmt: skip
        m = len(states) // max(len(self.segments), 1)
        out = []
        for i, s in enumerate(self.segments):
            rows = roll.pos[i * m : (i + 1) * m]
            u = s.t / self.dt_s
            j = np.minimum(u.astype(int), roll.times.size - 2)
            f = (u - j)[None, :, None]
            out.append(rows[:, j] * (1 - f) + rows[:, j + 1] * f)  # (M, K, 3)
        return out

    def residuals(self, cfg: PhysicsConfig, iterations: int = 3) -> list[FloatArray]:
        """Each segment's position residuals [m] (K, 3) after refitting its initial state."""
        n = len(self.segments)
        if n == 0:
            return []
        eps = np.array([1e-4] * 3 + [1e-3] * 3)
        state = self.start.copy()
        for _ in range(iterations):
            batch = np.repeat(state[:, None], 7, axis=1)
            for j in range(6):
                batch[:, j + 1, j] += eps[j]
            pos = self._positions(batch.reshape(-1, 6), np.repeat(self.spin, 7, axis=0), cfg)
            for i, s in enumerate(self.segments):
                r0 = (pos[i][0] - s.pos).ravel()
                jac = ((pos[i][1:] - pos[i][0][None]).reshape(6, -1) / eps[:, None]).T
                step, *_ = np.linalg.lstsq(jac, -r0, rcond=None)
                state[i] += step
        pos = self._positions(state, self.spin, cfg)
        return [p[0] - s.pos for p, s in zip(pos, self.segments, strict=True)]


def _flight_config(base: PhysicsConfig, x: Sequence[float] | FloatArray) -> PhysicsConfig:
    cd, slope, inv_max = (float(v) for v in x)
    return replace(
        base, drag_coefficient=cd, lift_slope=slope, lift_max=1.0 / inv_max if inv_max > 1e-9 else math.inf
    )


def lagged(flights: EventFlights, cfg: PhysicsConfig, lag_s: float) -> EventFlights:
    """The event flights with each recorded velocity taken as the one `lag_s` [s] after its event (a
    tracker's estimate over a window that starts at the event): the velocity at the event is
    v - a(v, w) lag_s, a the model's acceleration."""
    if lag_s == 0.0 or not len(flights):
        return flights
    return replace(flights, vel=flights.vel - ph.acceleration(flights.vel, flights.spin, cfg) * lag_s)


def fit_flight(
    flights: EventFlights,
    segments: Sequence[Segment],
    base: PhysicsConfig,
    *,
    linear_lift: bool = False,
    event_weight: float = 1.0,
) -> PhysicsConfig:
    """Drag and lift curve that best fly the event flights to their bounces and the tracks' samples.

    Each data set weighs as one (the events' residuals times `event_weight`), each flight or track
    equally within it, residuals scaled by their typical size (`EVENT_SCALE_M`, `TRACK_SCALE_M`).
    """
    return _fit_flight(flights, segments, base, linear_lift=linear_lift, event_weight=event_weight)[0]


def fit_flight_and_lag(
    flights: EventFlights, segments: Sequence[Segment], base: PhysicsConfig, *, event_weight: float = 1.0
) -> tuple[PhysicsConfig, float]:
    """`fit_flight` with one more unknown, the lag [s] after its event at which the events' velocities
    were measured (`lagged`); the tracks (raw positions) pin the drag that the lag would otherwise trade
    against. A diagnostic of the event data: the lag and the coefficients it implies."""
    return _fit_flight(flights, segments, base, event_weight=event_weight, fit_lag=True)


def _fit_flight(
    flights: EventFlights,
    segments: Sequence[Segment],
    base: PhysicsConfig,
    *,
    linear_lift: bool = False,
    event_weight: float = 1.0,
    fit_lag: bool = False,
) -> tuple[PhysicsConfig, float]:
    tracks = TrackFit(segments)
    n_e = max(len(flights), 1)

    def resid(x: FloatArray) -> FloatArray:
        cfg = _flight_config(base, x[:3])
        parts = []
        if len(flights):
            f = lagged(flights, cfg, float(x[3])) if fit_lag else flights
            cr = landing(f, cfg)
            d = np.nan_to_num(cr.pos[:, :2] - f.bounce_pos[:, :2], nan=1.0)
            parts.append(event_weight * d.ravel() / EVENT_SCALE_M / math.sqrt(n_e))
        for r in tracks.residuals(cfg):
            parts.append(r.ravel() / TRACK_SCALE_M / math.sqrt(r.size / 2 * max(len(segments), 1)))
        return np.concatenate(parts)

    if not len(flights) and not segments:
        raise InputError("identify: no flights to fit (no event pairs ending in a bounce, no track segments)")
    x0 = [0.45, 0.5, 0.0 if linear_lift else 1.0]
    lo, hi = [0.1, 0.0, 0.0], [1.0, 4.0, 1e-10 if linear_lift else 20.0]
    if fit_lag:
        x0, lo, hi = [*x0, 0.0], [*lo, -0.05], [*hi, 0.1]
    sol = least_squares(
        resid, np.array(x0), bounds=(lo, hi), loss="soft_l1", f_scale=1.0, diff_step=1e-3
    )  # fmt: skip
    return _flight_config(base, sol.x[:3]), float(sol.x[3]) if fit_lag else 0.0
