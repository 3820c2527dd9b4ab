"""Hit-point candidates along the predicted ball trajectory, scored.

A candidate is a predicted sample (time, ball centre, ball velocity) after the first bounce on the
robot's half, far enough ahead to swing (`min_lead_s`), whose racket centre (the ball centre less
the ball radius and half the blade's thickness toward the opponent) lies in the hitting region.
Each is scored (higher is better) by four terms, each scaled to about [-1, 1]:

* time to reach: slack = (t - t_now) - t_reach, with t_reach = max_j |q_seed,j - q_j| / dq_max,j
  + `accel_time_s` (the region cell's seed configuration against the arm's configuration now);
  s = clip(slack / `slack_scale_s`, -1, 1);
* joint-limit margin of the cell's seed: s = clip(margin / `margin_scale_rad`, 0, 1);
* ball height: s = -|z - `preferred_height_m`| / `height_scale_m` (a ball near the top of its
  bounce moves slowly up and down, so a timing error costs little);
* prediction uncertainty: the position standard deviation propagated from the estimate's
  covariance, sigma^2(t) = (tr P_pp + (t - t_est)^2 tr P_vv) / 3; s = -sigma / `sigma_scale_m`.

The total is the weighted sum. `candidates` returns them best first, spaced in time by at least
`spacing_s`, so that a second choice is a different hit and not the neighbour of a failed one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from planning.region import HittingRegion
from prediction.table import BALL_RADIUS_M, HALF_LENGTH_M, HALF_WIDTH_M
from prediction.types import BallPrediction
from ttbot.config import check, check_positive

FloatArray = NDArray[np.float64]

BLADE_HALF_THICKNESS_M = 0.008  # the URDF's blade cylinder is 16 mm thick, centred on racket_center
CONTACT_OFFSET_M = BALL_RADIUS_M + BLADE_HALF_THICKNESS_M  # ball centre to racket centre at contact [m]


@dataclass(frozen=True, kw_only=True)
class HitPointConfig:
    """Candidate selection and scoring.

    Attributes:
        min_lead_s: earliest hit after now [s] (time to compute and start a swing).
        min_height_m: lowest ball centre above the table surface for a hit [m].
        accel_time_s: added to the full-speed travel time to reach a seed [s].
        slack_scale_s, margin_scale_rad, preferred_height_m, height_scale_m, sigma_scale_m: scales
            of the terms (see the module docstring).
        weight_time, weight_margin, weight_height, weight_uncertainty: the terms' weights [-].
        spacing_s: least time between two returned candidates [s].
        max_candidates: candidates returned [-].
    """

    min_lead_s: float = 0.06
    min_height_m: float = 0.06
    accel_time_s: float = 0.12
    slack_scale_s: float = 0.15
    margin_scale_rad: float = 0.5
    preferred_height_m: float = 0.30
    height_scale_m: float = 0.25
    sigma_scale_m: float = 0.05
    weight_time: float = 1.0
    weight_margin: float = 0.5
    weight_height: float = 0.7
    weight_uncertainty: float = 0.5
    spacing_s: float = 0.03
    max_candidates: int = 5

    def __post_init__(self) -> None:
        check_positive(
            self, "slack_scale_s", "margin_scale_rad", "height_scale_m", "sigma_scale_m", "spacing_s"
        )
        for f in (
            "min_lead_s",
            "accel_time_s",
            "weight_time",
            "weight_margin",
            "weight_height",
            "weight_uncertainty",
        ):
            check(getattr(self, f) >= 0, self, f, ">= 0", getattr(self, f))
        check(self.max_candidates >= 1, self, "max_candidates", ">= 1", self.max_candidates)


@dataclass(frozen=True)
class HitCandidate:
    """One scored hit point.

    Attributes:
        t: absolute hit time [s]. ball_pos: ball centre [m]. ball_vel: ball velocity [m/s].
        seed: the region's seed configuration for its cell [rad].
        alt_seed: a second IK start: the cell's sampled configuration, when it differs [rad].
        score: the weighted total. terms: each term's value before weighting.
        slack_s: time to spare after reaching the seed [s]. sigma_m: predicted position std [m].
    """

    t: float
    ball_pos: FloatArray
    ball_vel: FloatArray
    seed: FloatArray
    score: float
    terms: dict[str, float]
    slack_s: float
    sigma_m: float
    alt_seed: FloatArray | None = None


def hittable_window(
    prediction: BallPrediction, t_now: float, bounced: bool = False
) -> tuple[NDArray[np.bool_], str]:
    """Which samples come after the first bounce on the robot's half and ahead of `t_now`, with a
    reason when there are none. `bounced`: the ball is known to have bounced on the robot's half
    already, so a bounce the prediction shows is its second, and the window ends there."""
    times = prediction.times
    ahead = times >= t_now
    bt = prediction.bounce_t
    if bounced:
        after = np.ones(times.size, dtype=bool) if not math.isfinite(bt) else times < bt
    elif math.isfinite(bt):
        if prediction.bounce_pos[0] >= 0:
            return np.zeros(times.size, dtype=bool), "the predicted bounce is on the opponent's half"
        after = times > bt
    else:
        # no bounce ahead of a ball over the robot's half: it has bounced already
        s = prediction.state
        if not (s.pos[0] < 0 and s.pos[2] > 0):
            return np.zeros(times.size, dtype=bool), "no bounce on the robot's half is predicted"
        after = np.ones(times.size, dtype=bool)
    ok = ahead & after & (prediction.samples[:, 0] < 0)
    # the ball must be met before it bounces a second time (a short ball can bounce twice on the
    # robot's half): the window ends where, over the table and after the first bounce, the ball comes
    # back down to the surface (the rollout need not model that second bounce)
    x, y, z = prediction.samples[:, 0], prediction.samples[:, 1], prediction.samples[:, 2]
    vz = prediction.sample_vel[:, 2]
    over = (np.abs(x) <= HALF_LENGTH_M) & (np.abs(y) <= HALF_WIDTH_M)
    down = after & over & (vz < 0) & (z <= BALL_RADIUS_M + 0.002)
    if down.any():
        ok[int(np.flatnonzero(down)[0]) :] = False
    return ok, "" if ok.any() else "the ball's predicted flight after its bounce is already past"


@dataclass(frozen=True)
class _Reachable:
    """The predicted samples that could be hit: their indices in the prediction, ball centres [m], times
    [s], and their region cells' joint-limit margins [rad], seeds and sampled configurations [rad]."""

    idx: NDArray[np.intp]
    pos: FloatArray
    t: FloatArray
    margin: FloatArray
    seeds: FloatArray
    sampled: FloatArray


def _reachable(
    prediction: BallPrediction, t_now: float, region: HittingRegion, c: HitPointConfig, bounced: bool
) -> tuple[_Reachable | None, str]:
    """The samples in the hittable window, at least `min_height_m` high, whose racket centre lies in
    an occupied cell of the region; None and the reason when there are none."""
    window, why = hittable_window(prediction, t_now + c.min_lead_s, bounced)
    if not window.any():
        return None, why
    idx = np.flatnonzero(window & (prediction.samples[:, 2] >= c.min_height_m))
    if idx.size == 0:
        return None, "the ball stays below the lowest hitting height after its bounce"
    pos = prediction.samples[idx]
    racket = pos - np.array([CONTACT_OFFSET_M, 0.0, 0.0])
    cells, inside = region.index(racket)
    ci, cj, ck = cells.T
    ok = inside & region.occupied[ci, cj, ck]
    if not ok.any():
        return None, "unreachable: the predicted trajectory after the bounce never enters the hitting region"
    ci, cj, ck = ci[ok], cj[ok], ck[ok]
    idx, pos, margin = idx[ok], pos[ok], region.margin[ci, cj, ck]
    seeds, sampled = region.seeds[ci, cj, ck], region.sampled[ci, cj, ck]
    return _Reachable(idx, pos, prediction.times[idx], margin, seeds, sampled), ""


def _score_terms(
    prediction: BallPrediction, r: _Reachable, t_now: float, q_now: FloatArray, dq_max: FloatArray,
    c: HitPointConfig,
) -> tuple[dict[str, FloatArray], FloatArray, FloatArray]:  # fmt: skip
    """Each sample's score terms (the module docstring), its time slack [s] and its predicted position
    standard deviation [m]."""
    reach = np.max(np.abs(r.seeds - q_now) / dq_max, axis=1) + c.accel_time_s
    slack = (r.t - t_now) - reach
    cov = prediction.cov
    sigma = np.sqrt(
        np.maximum(np.trace(cov[0:3, 0:3]) + (r.t - prediction.t) ** 2 * np.trace(cov[3:6, 3:6]), 0) / 3
    )
    terms = {
        "time": np.clip(slack / c.slack_scale_s, -1.0, 1.0),
        "margin": np.clip(r.margin / c.margin_scale_rad, 0.0, 1.0),
        "height": -np.abs(r.pos[:, 2] - c.preferred_height_m) / c.height_scale_m,
        "uncertainty": -sigma / c.sigma_scale_m,
    }
    return terms, slack, sigma


def candidates(
    prediction: BallPrediction, t_now: float, q_now: FloatArray, dq_max: FloatArray, region: HittingRegion,
    config: HitPointConfig | None = None, bounced: bool = False,
) -> tuple[list[HitCandidate], str]:  # fmt: skip
    """Scored hit candidates, best first, and a reason when there are none (see the module docstring;
    `bounced` as for `hittable_window`)."""
    c = config or HitPointConfig()
    r, why = _reachable(prediction, t_now, region, c, bounced)
    if r is None:
        return [], why
    refined = np.any(r.seeds != r.sampled, axis=1)
    terms, slack, sigma = _score_terms(prediction, r, t_now, q_now, dq_max, c)
    score = (
        c.weight_time * terms["time"]
        + c.weight_margin * terms["margin"]
        + c.weight_height * terms["height"]
        + c.weight_uncertainty * terms["uncertainty"]
    )
    out: list[HitCandidate] = []
    times = r.t.tolist()
    for k in np.argsort(-score).tolist():
        if any(abs(times[k] - h.t) < c.spacing_s for h in out):
            continue
        out.append(
            HitCandidate(
                t=float(r.t[k]),
                ball_pos=r.pos[k].copy(),
                ball_vel=prediction.sample_vel[r.idx[k]].copy(),
                seed=r.seeds[k].copy(),
                score=float(score[k]),
                terms={name: float(v[k]) for name, v in terms.items()},
                slack_s=float(slack[k]),
                sigma_m=float(sigma[k]),
                alt_seed=r.sampled[k].copy() if refined[k] else None,
            )
        )
        if len(out) >= c.max_candidates:
            break
    return out, ""


def candidate_at(
    prediction: BallPrediction, t: float, t_now: float, seed: FloatArray, region: HittingRegion,
    config: HitPointConfig | None = None, bounced: bool = False,
) -> HitCandidate | None:  # fmt: skip
    """The candidate at exactly time `t` [s] (the ball interpolated between samples), for a re-plan
    that keeps the running plan's hit time; None when the new prediction puts the ball there out of
    the hittable window or the region. It scores +inf: it is tried first."""
    c = config or HitPointConfig()
    window, _ = hittable_window(prediction, t_now + c.min_lead_s, bounced)
    times = prediction.times
    k = int(np.searchsorted(times, t)) - 1
    if k < 0 or k + 1 >= times.size or not (window[k] and window[k + 1]):
        return None
    u = (t - times[k]) / (times[k + 1] - times[k])
    pos = (1 - u) * prediction.samples[k] + u * prediction.samples[k + 1]
    vel = (1 - u) * prediction.sample_vel[k] + u * prediction.sample_vel[k + 1]
    if pos[2] < c.min_height_m or not region.contains(pos - np.array([CONTACT_OFFSET_M, 0.0, 0.0]))[0]:
        return None
    return HitCandidate(
        t=float(t), ball_pos=pos, ball_vel=vel, seed=np.array(seed, dtype=np.float64), score=math.inf,
        terms={"continuation": 1.0}, slack_s=math.nan, sigma_m=math.nan,
    )  # fmt: skip
