"""Identify the ball model (`PhysicsConfig`) from recorded flights: `ttbot identify`.

Three parts, fitted in order, each by robust nonlinear least squares (scipy's `least_squares`,
soft-L1 loss), on the flights of `prediction.identify_data` (rally events flown to their next
bounce, and the free flights of sampled tracks with a measured spin):

1. flight: drag C_D and the lift curve C_L(S) (`prediction.identify_flight`). Event times are not
   fitted (their timestamps carry a lag, reported as a residual); track timestamps are replaced by
   the evenly spaced frame times they jitter around;
2. spin decay k_w [1/s], from w_z across consecutive events (`prediction.identify_bounce`);
3. table bounce: restitution at knots of the normal impact speed, the friction's slip gain and
   Coulomb cap, and the spin's coupling (`prediction.identify_bounce`).

The residual spread of restitution and lift (robust standard deviations over the training flights,
`spreads`) is recorded too, for a world that draws real balls' variety. Published ranges as a sanity
check: C_D 0.40-0.55, table restitution 0.88-0.95, friction 0.1-0.25.

Here: the split into training and validation data (`split`), the fit in order (`identify`), the
spreads, and the TOML file of the identified fields (`to_toml`); the report's parts are in
`prediction.identify_report`.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from prediction import physics as ph
from prediction.coefficients import PhysicsConfig
from prediction.identify_bounce import fit_bounce, fit_spin_decay, impacts
from prediction.identify_data import EventFlights, Segment
from prediction.identify_flight import fit_flight, landing_errors
from prediction.identify_report import bounce_report, flight_report, lag_check, published_check
from prediction.recorded import Event, consecutive

FloatArray = NDArray[np.float64]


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
        "flight": {"train": flight_report(train_f, train_s, cfg), "val": flight_report(val_f, val_s, cfg)},
        "spin_decay": {"per_s": kw, "pairs": len(pairs)},
        "bounce": {
            "before_fit_val": bounce_report(val_f, before),
            "train": bounce_report(train_f, cfg),
            "val": bounce_report(val_f, cfg),
        },
        "spread": {"restitution_std": cfg.restitution_spread, "lift_rel_std": cfg.lift_spread},
        "published": published_check(cfg),
    }
    if len(train_f) and train_s:
        report["event_state_lag"] = lag_check(train_f, train_s, val_f, val_s, cfg, event_weight)
    return Identification(cfg, report)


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
