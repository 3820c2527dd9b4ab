"""The report of `prediction.identify`: each part's residuals on a split, and the checks.

`flight_report` (event flights' landings and net clearance, track segments' RMS, beside the plain
`REFERENCE` ball), `bounce_report` (the recorded bounces' residuals), `published_check` (the
coefficients against their `PUBLISHED` ranges) and `lag_check` (a diagnostic of the event data).
Figures are rounded to 0.01 in the report's units (cm, mm, ms, m/s).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from prediction.coefficients import PhysicsConfig
from prediction.identify_bounce import bounce_residuals
from prediction.identify_data import EventFlights, Segment
from prediction.identify_flight import (
    TrackFit,
    fit_flight_and_lag,
    lagged,
    landing,
    landing_errors,
    net_clearance,
)

FloatArray = NDArray[np.float64]
PUBLISHED = {"drag_coefficient": (0.40, 0.55), "restitution": (0.88, 0.95), "friction": (0.1, 0.25)}
REFERENCE = PhysicsConfig(drag_coefficient=0.5, lift_slope=0.1754, spin_decay_per_s=0.0)
"""The plain reference: C_D 0.5 and a linear Magnus term k_m (w x v) with k_m = 0.001."""


def _pct(x: FloatArray, q: float, scale: float = 1.0) -> float | None:
    x = x[np.isfinite(x)]
    return round(float(np.percentile(x, q)) * scale, 2) if x.size else None


def flight_report(flights: EventFlights, segments: Sequence[Segment], cfg: PhysicsConfig) -> dict:
    """The flight model `cfg` on event flights (next bounce's xy [cm], time [ms], those that never come
    down or go under the net, per first event; the `REFERENCE` ball beside it) and on track segments
    (RMS position residual [mm], initial states refitted)."""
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
        rms = np.array([np.sqrt(np.mean(np.sum(r**2, axis=1))) for r in TrackFit(segments).residuals(cfg, 6)])
        out |= {
            "tracks": len(segments),
            "track_rms_mm_median": _pct(rms, 50, 1000),
            "track_rms_mm_p90": _pct(rms, 90, 1000),
        }
    return out


def bounce_report(flights: EventFlights, cfg: PhysicsConfig) -> dict:
    """Median residuals of the bounce model `cfg` on the recorded bounces (`bounce_residuals`) [m/s]."""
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
        "val_with_lag": flight_report(lagged(val_f, lag_cfg, lag_s), val_s, lag_cfg),
        "val_states_as_recorded": flight_report(val_f, [], lag_cfg),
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
