"""Identify the ball model (`PhysicsConfig`) from recorded flights: `ttbot identify`.

Three parts, fitted in order, each by robust nonlinear least squares (scipy's `least_squares`,
soft-L1 loss):

1. Flight: drag C_D and the lift curve C_L(S) = c S / (1 + c S / C_max) (`prediction.physics`),
   from (a) rally events: the state after a shot or bounce flown to the table, against where the ball
   next bounced [m, xy]; and (b) sampled tracks with a measured spin: each free flight before the
   first bounce, its own initial position and velocity fitted inside (variable projection: a
   batched Gauss-Newton per flight for every trial of the coefficients), against the recorded
   positions [m]. Event times are not fitted (their timestamps carry a lag, reported as a residual);
   track timestamps are replaced by the evenly spaced frame times they jitter around.
2. Spin decay k_w [1/s]: a table bounce's friction acts in the table's plane, so the spin about the
   vertical, w_z, changes in flight only; k_w is the median of ln(w_z before / w_z after) / dt over
   consecutive events.
3. Table bounce: restitution at knots of the normal impact speed, the friction's slip gain and
   Coulomb cap, and the spin's coupling, from each recorded bounce's state after it (velocity and
   spin) against the bounce model applied to the state flown from the event before it.

The residual spread of restitution and lift (robust standard deviations over the training flights)
is recorded too, for a world that draws real balls' variety. Published ranges as a sanity check:
C_D 0.40-0.55, table restitution 0.88-0.95, friction 0.1-0.25.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

from prediction import physics as ph
from prediction.coefficients import PhysicsConfig
from prediction.recorded import Event, consecutive, first_bounce_bottom
from prediction.table import NET_HEIGHT_M
from ttbot.errors import InputError

FloatArray = NDArray[np.float64]
RESTITUTION_KNOTS_MPS = (1.5, 2.5, 3.5)
EVENT_SCALE_M = 0.05  # typical bounce-point residual of one event flight [m]
TRACK_SCALE_M = 0.004  # typical position residual of one track sample [m]


@dataclass(frozen=True)
class Segment:
    """A recorded free flight: times from its first sample [s] (K,), centres [m] (K, 3), spin [rad/s]."""

    t: FloatArray
    pos: FloatArray
    spin: FloatArray
    name: str = ""


def regular_times(t: FloatArray) -> FloatArray:
    """Evenly spaced frame times [s] that jittered stamps `t` stand for (dropped frames kept as gaps).

    The frame period b is searched within +-10 % of the median gap between stamps: for each b the
    frames' phase is the circular mean of t / b mod 1, each stamp goes to its nearest frame, and the
    b of least squared residual wins; a least-squares line through (frame, stamp) gives the times.
    Right while the jitter stays below half a frame.
    """
    t = np.asarray(t, dtype=np.float64)
    if t.size < 3:
        return t.copy()
    step = float(np.median(np.diff(t)))
    if not step > 0:
        return t.copy()
    rel = t - t[0]
    best, best_k = math.inf, np.arange(t.size, dtype=np.float64)
    for b in step * np.linspace(0.9, 1.1, 201):
        u = rel / b
        phase = math.atan2(np.sin(2 * np.pi * u).mean(), np.cos(2 * np.pi * u).mean()) / (2 * np.pi)
        k = np.round(u - phase)
        if np.any(np.diff(k) < 1):  # two stamps on one frame
            continue
        cost = float(np.sum((u - phase - k) ** 2))
        if cost < best:
            best, best_k = cost, k
    slope, icept = np.polyfit(best_k, t, 1)
    return icept + slope * best_k


def first_bounce_index(pos: FloatArray) -> int | None:
    """Index of the lowest sample at a track's first bounce (z < 0.06 m, falling then rising; the last of
    a run of equal lowest heights), or None (`recorded.first_bounce_bottom`)."""
    bottom = first_bounce_bottom(pos[:, 2])
    return None if bottom is None else bottom[1]


def track_segment(t: FloatArray, pos: FloatArray, spin: FloatArray, name: str = "", min_points: int = 10) -> (
    Segment | None
):  # fmt: skip
    """A track's free flight before its first bounce (the two samples nearest the bounce dropped), or None
    when it has fewer than `min_points` samples."""
    ts = regular_times(t)
    j = first_bounce_index(pos)
    end = len(ts) if j is None else max(j - 1, 0)
    if end < min_points:
        return None
    return Segment(ts[:end] - ts[0], np.asarray(pos[:end], dtype=np.float64), np.asarray(spin, float), name)


@dataclass(frozen=True)
class EventFlights:
    """Flights from rally events: the state after event a (pos [m], vel [m/s], spin [rad/s], (N, 3)),
    the next bounce's centre [m] (N, 3) and time after a [s] (N,), and each flight's kind ('a>b')."""

    pos: FloatArray
    vel: FloatArray
    spin: FloatArray
    bounce_pos: FloatArray
    dt: FloatArray
    kinds: tuple[str, ...]
    after: tuple[Event, ...] = field(default=())

    @staticmethod
    def of(pairs: Sequence[tuple[Event, Event]]) -> EventFlights:
        """The flights of (event, next bounce) pairs."""
        if not pairs:
            z = np.zeros((0, 3))
            return EventFlights(z, z, z, z, np.zeros(0), ())
        a, b = zip(*pairs, strict=True)
        return EventFlights(
            np.array([e.pos for e in a]),
            np.array([e.vel for e in a]),
            np.array([e.spin for e in a]),
            np.array([e.pos for e in b]),
            np.array([y.t - x.t for x, y in pairs]),
            tuple(f"{x.kind}>{y.kind}" for x, y in pairs),
            tuple(b),
        )

    def __len__(self) -> int:
        return len(self.dt)

    def subset(self, mask: NDArray[np.bool_]) -> EventFlights:
        """The flights where `mask` holds."""
        idx = np.flatnonzero(mask)
        return EventFlights(
            self.pos[idx],
            self.vel[idx],
            self.spin[idx],
            self.bounce_pos[idx],
            self.dt[idx],
            tuple(self.kinds[i] for i in idx),
            tuple(self.after[i] for i in idx) if self.after else (),
        )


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


class _TrackFit:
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
    tracks = _TrackFit(segments)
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


def robust_std(x: FloatArray) -> float:
    """1.4826 x the median absolute deviation (the standard deviation of a normal sample)."""
    x = x[np.isfinite(x)]
    return float(1.4826 * np.median(np.abs(x - np.median(x)))) if x.size else 0.0


def spreads(flights: EventFlights, cfg: PhysicsConfig) -> tuple[float, float]:
    """Robust spread of (restitution, relative lift) over the flights: each bounce's own restitution
    (recorded v_z out / flown v_z in) against the model's, and each flight's lift scale that lands it
    nearest its bounce (the best of 19 scales from 0.2 to 2) around 1. Tracker errors count as spread:
    these are upper bounds."""
    ok, v_in, _ = impacts(flights, cfg)
    e_rec = np.array([flights.after[i].vel[2] for i in ok]) / np.maximum(-v_in[:, 2], 1e-6)
    e_mod = ph.restitution(np.abs(v_in[:, 2]), cfg)
    scales = np.linspace(0.2, 2.0, 19)
    errs = np.array(
        [
            landing_errors(flights, replace(cfg, lift_slope=cfg.lift_slope * s, lift_max=cfg.lift_max * s))
            for s in scales
        ]
    )
    best = scales[np.nanargmin(np.nan_to_num(errs, nan=np.inf), axis=0)]
    return robust_std(e_rec - e_mod), robust_std(best - 1.0)


def split(
    keys: Sequence[str], holdout: Callable[[str], bool] | None = None, fraction: float = 0.2
) -> NDArray[np.bool_]:
    """Validation mask: where `holdout(key)` holds, else a deterministic `fraction` of the keys by hash."""
    if holdout is not None:
        return np.array([holdout(k) for k in keys], dtype=bool)
    h = [int(hashlib.sha256(k.encode()).hexdigest()[:8], 16) / 0xFFFFFFFF for k in keys]
    return np.array(h) < fraction


@dataclass(frozen=True)
class Identification:
    """An identified ball model and the fit's report (residuals per part on the training and
    validation data, the coefficients against the published ranges)."""

    config: PhysicsConfig
    report: dict


PUBLISHED = {"drag_coefficient": (0.40, 0.55), "restitution": (0.88, 0.95), "friction": (0.1, 0.25)}
REFERENCE = PhysicsConfig(drag_coefficient=0.5, lift_slope=0.1754, spin_decay_per_s=0.0)
"""The plain reference: C_D 0.5 and a linear Magnus term k_m (w x v) with k_m = 0.001."""


def _pct(x: FloatArray, q: float, scale: float = 1.0) -> float | None:
    x = x[np.isfinite(x)]
    return round(float(np.percentile(x, q)) * scale, 2) if x.size else None


def _flight_report(flights: EventFlights, segments: Sequence[Segment], cfg: PhysicsConfig) -> dict:
    out: dict = {"events": len(flights)}
    if len(flights):
        cr = landing(flights, cfg)
        e = np.linalg.norm(cr.pos[:, :2] - flights.bounce_pos[:, :2], axis=1)
        ref = landing_errors(flights, REFERENCE)
        first = np.array([k.split(">")[0] for k in flights.kinds])
        out |= {
            "bounce_xy_cm_median": _pct(e, 50, 100),
            "bounce_xy_cm_p90": _pct(e, 90, 100),
            "reference_bounce_xy_cm_median": _pct(ref, 50, 100),
            "never_down": int(np.isnan(e).sum()),
            "under_net": int(np.sum(net_clearance(flights, cfg) < 0)),
            "bounce_time_ms_median": _pct(cr.t - flights.dt, 50, 1000),
            "by_first_event": {
                kind: {
                    "n": int((first == kind).sum()),
                    "bounce_xy_cm_median": _pct(e[first == kind], 50, 100),
                    "reference_bounce_xy_cm_median": _pct(ref[first == kind], 50, 100),
                }
                for kind in sorted(set(first))
            },
        }
    if segments:
        rms = np.array(
            [np.sqrt(np.mean(np.sum(r**2, axis=1))) for r in _TrackFit(segments).residuals(cfg, 6)]
        )
        out |= {
            "tracks": len(segments),
            "track_rms_mm_median": _pct(rms, 50, 1000),
            "track_rms_mm_p90": _pct(rms, 90, 1000),
        }
    return out


def _bounce_report(flights: EventFlights, cfg: PhysicsConfig) -> dict:
    if not len(flights):
        return {"bounces": 0}
    r = bounce_residuals(flights, cfg)
    return {
        "bounces": len(r),
        "vel_mps_median": _pct(np.linalg.norm(r[:, :3], axis=1), 50),
        "vz_mps_median": _pct(np.abs(r[:, 2]), 50),
        "vt_mps_median": _pct(np.linalg.norm(r[:, :2], axis=1), 50),
        "surface_spin_mps_median": _pct(np.linalg.norm(r[:, 3:5], axis=1), 50),
    }


def identify(
    events: Sequence[Event],
    segments: Sequence[Segment],
    *,
    base: PhysicsConfig | None = None,
    holdout_player: str | None = None,
    event_weight: float = 1.0,
) -> Identification:
    """Fit flight, spin decay and bounce (module docstring) on the training split; report both splits.

    Validation: the events of `holdout_player` (else a fifth of the rallies, by hash) and a fifth of
    the track segments (by hash of their names).
    """
    base = base or PhysicsConfig()
    pairs = consecutive(list(events))
    flights = EventFlights.of(pairs)
    hold = (lambda k: k.split("/")[0] == holdout_player) if holdout_player else None
    ev_val = split([b.rally for _, b in pairs], hold)
    seg_val = split([s.name for s in segments])
    train_f, val_f = flights.subset(~ev_val), flights.subset(ev_val)
    train_s = [s for s, v in zip(segments, seg_val, strict=True) if not v]
    val_s = [s for s, v in zip(segments, seg_val, strict=True) if v]
    kw = fit_spin_decay([p for p, v in zip(pairs, ev_val, strict=True) if not v])
    cfg = fit_flight(train_f, train_s, replace(base, spin_decay_per_s=kw), event_weight=event_weight)
    before = cfg
    if len(train_f):  # every flight ends in a recorded bounce (`consecutive`)
        cfg = fit_bounce(train_f, cfg)
    e_spread, l_spread = spreads(train_f, cfg) if len(train_f) else (0.0, 0.0)
    cfg = replace(cfg, restitution_spread=round(e_spread, 4), lift_spread=round(l_spread, 4))
    report = {
        "data": {"events": len(events), "event_flights": len(flights), "tracks": len(segments)},
        "split": {
            "holdout": f"player {holdout_player}" if holdout_player else "a fifth of the rallies by hash",
            "event_flights_train": len(train_f),
            "event_flights_val": len(val_f),
            "tracks_train": len(train_s),
            "tracks_val": len(val_s),
        },
        "flight": {"train": _flight_report(train_f, train_s, cfg), "val": _flight_report(val_f, val_s, cfg)},
        "spin_decay": {"per_s": kw, "pairs": len(pairs)},
        "bounce": {
            "before_fit_val": _bounce_report(val_f, before),
            "train": _bounce_report(train_f, cfg),
            "val": _bounce_report(val_f, cfg),
        },
        "spread": {"restitution_std": cfg.restitution_spread, "lift_rel_std": cfg.lift_spread},
        "published": published_check(cfg),
    }
    if len(train_f) and train_s:
        report["event_state_lag"] = lag_check(train_f, train_s, val_f, val_s, cfg, event_weight)
    return Identification(cfg, report)


def lag_check(
    train_f: EventFlights,
    train_s: Sequence[Segment],
    val_f: EventFlights,
    val_s: Sequence[Segment],
    cfg: PhysicsConfig,
    event_weight: float = 1.0,
) -> dict:
    """A diagnostic of the event data, not part of the identified ball: `fit_flight_and_lag` on the
    training split, and on the validation split the flights' residuals with that lag and drag and lift
    (bounce time bias included, which neither fit sees; the identified ball's is in the flight report),
    beside the same ball flown from the recorded states as they are (what `ttbot sim fly` does with a
    ball file of them)."""
    lag_cfg, lag_s = fit_flight_and_lag(train_f, train_s, cfg, event_weight=event_weight)
    return {
        "lag_ms": round(1000 * lag_s, 1),
        "drag_coefficient": round(lag_cfg.drag_coefficient, 4),
        "lift_slope": round(lag_cfg.lift_slope, 4),
        "lift_max": round(lag_cfg.lift_max, 4),
        "val_with_lag": _flight_report(lagged(val_f, lag_cfg, lag_s), val_s, lag_cfg),
        "val_states_as_recorded": _flight_report(val_f, [], lag_cfg),
    }


def published_check(cfg: PhysicsConfig) -> dict:
    """Each identified coefficient beside its published range, and whether it lies inside."""
    e = [float(v) for v in cfg.restitution_values]
    rows = {
        "drag_coefficient": (cfg.drag_coefficient, *PUBLISHED["drag_coefficient"]),
        "restitution_min": (min(e), *PUBLISHED["restitution"]),
        "restitution_max": (max(e), *PUBLISHED["restitution"]),
        "friction": (cfg.friction, *PUBLISHED["friction"]),
    }
    return {
        k: {"value": round(v, 4), "published": [lo, hi], "inside": lo <= v <= hi}
        for k, (v, lo, hi) in rows.items()
    }


IDENTIFIED_FIELDS = (
    "drag_coefficient",
    "lift_slope",
    "lift_max",
    "spin_decay_per_s",
    "restitution_speeds_mps",
    "restitution_values",
    "slip_gain",
    "friction",
    "bounce_spin_coupling",
    "restitution_spread",
    "lift_spread",
)


def to_toml(cfg: PhysicsConfig, header: str = "") -> str:
    """The identified fields of `cfg` as a TOML file `ttbot.config.load(PhysicsConfig, path)` reads."""

    def fmt(v: float) -> str:
        return "inf" if v == math.inf else repr(float(f"{v:.6g}"))

    lines = [f"# {h}" if h else "#" for h in header.splitlines()]
    for name in IDENTIFIED_FIELDS:
        v = getattr(cfg, name)
        text = "[" + ", ".join(fmt(float(x)) for x in v) + "]" if isinstance(v, tuple) else fmt(float(v))
        lines.append(f"{name} = {text}")
    return "\n".join(lines) + "\n"
