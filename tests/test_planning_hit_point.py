"""Tests of planning.hit_point: candidates after the bounce, in the region, scored."""

from __future__ import annotations

import numpy as np
from predictions import physics_prediction as predict

import robots
from planning.hit_point import CONTACT_OFFSET_M, HitPointConfig, candidate_at, candidates
from planning.region import hitting_region

SPEC = robots.load("kr6")


def test_candidates_follow_the_bounce_inside_the_region() -> None:
    """Every candidate comes after the predicted bounce and the lead time, its racket centre lies in the
    region, candidates are spaced in time and sorted by score."""
    region = hitting_region(SPEC)
    cfg = HitPointConfig()
    pred = predict(np.array([1.2, 0.0, 0.25]), np.array([-5.5, 0.0, 1.5]))
    cands, why = candidates(pred, 0.0, SPEC.q_ready, SPEC.dq_max, region, cfg)
    assert cands and why == ""
    for c in cands:
        assert c.t > pred.bounce_t and c.t >= cfg.min_lead_s
        assert region.contains(c.ball_pos - np.array([CONTACT_OFFSET_M, 0, 0]))[0]
        assert set(c.terms) == {"time", "margin", "height", "uncertainty"}
    scores = [c.score for c in cands]
    assert scores == sorted(scores, reverse=True)
    times = sorted(c.t for c in cands)
    assert np.all(np.diff(times) >= cfg.spacing_s - 1e-9)


def test_uncertainty_lowers_the_score() -> None:
    """The same ball with a less certain estimate scores its candidates lower."""
    region = hitting_region(SPEC)
    pos, vel = np.array([1.2, 0.0, 0.25]), np.array([-5.5, 0.0, 1.5])
    sure, _ = candidates(predict(pos, vel), 0.0, SPEC.q_ready, SPEC.dq_max, region)
    unsure, _ = candidates(predict(pos, vel, vel_std=0.3), 0.0, SPEC.q_ready, SPEC.dq_max, region)
    assert unsure[0].score < sure[0].score
    assert unsure[0].sigma_m > sure[0].sigma_m


def test_no_candidates_without_a_bounce_on_the_robots_half() -> None:
    """A ball whose first bounce is on the opponent's half gets no candidates, with that reason."""
    region = hitting_region(SPEC)
    pred = predict(np.array([1.2, 0.0, 0.25]), np.array([-1.5, 0.0, 0.0]))
    cands, why = candidates(pred, 0.0, SPEC.q_ready, SPEC.dq_max, region)
    assert not cands
    assert "opponent" in why


def test_no_candidates_outside_the_region() -> None:
    """A ball that has just bounced steeply up, passing the arm 2 m above the table, has no
    candidates: unreachable."""
    region = hitting_region(SPEC)
    pred = predict(np.array([-0.5, 0.0, 0.03]), np.array([-2.0, 0.0, 8.0]))
    cands, why = candidates(pred, 0.0, SPEC.q_ready, SPEC.dq_max, region)
    assert not cands
    assert "unreachable" in why


def test_candidate_at_interpolates_the_ball_at_that_time() -> None:
    """The candidate at a given time between samples holds the ball interpolated there; out of the
    window (before the bounce) there is none."""
    region = hitting_region(SPEC)
    pred = predict(np.array([1.2, 0.0, 0.25]), np.array([-5.5, 0.0, 1.5]))
    best, _ = candidates(pred, 0.0, SPEC.q_ready, SPEC.dq_max, region)
    t = best[0].t + 0.004
    c = candidate_at(pred, t, 0.0, best[0].seed, region)
    assert c is not None and c.t == t and c.score == np.inf
    k = int(np.searchsorted(pred.times, t)) - 1
    assert pred.samples[k, 0] >= c.ball_pos[0] >= pred.samples[k + 1, 0]
    assert candidate_at(pred, pred.bounce_t - 0.05, 0.0, best[0].seed, region) is None


def test_no_candidate_after_a_second_bounce() -> None:
    """A short, slow ball that would bounce twice on the robot's half is only hittable before its second
    bounce: the window ends where it comes back down to the table."""
    from planning.hit_point import hittable_window

    pred = predict(np.array([0.3, 0.0, 0.2]), np.array([-2.0, 0.0, 0.5]))
    window, _ = hittable_window(pred, 0.0)
    assert window.any()
    last = int(np.flatnonzero(window)[-1])
    x, z = pred.samples[:, 0], pred.samples[:, 2]
    down = np.flatnonzero(
        (pred.times > pred.bounce_t) & (np.abs(x) < 1.37) & (z <= 0.022) & (pred.sample_vel[:, 2] < 0)
    )
    assert down.size and last < down[0]


def test_after_the_bounce_a_second_bounce_ends_the_window() -> None:
    """Once the ball has bounced on the robot's half, a bounce the prediction shows is the second: the
    ball is hittable only before it, not after it (the planner learns the first from its predictions)."""
    from planning.hit_point import hittable_window
    from planning.planner import HitPlanner

    # a slow heavy backspin ball (like the launcher's `backspin`): bounces near the net, rises, comes
    # down again on the robot's half
    spin = np.array([31.0, 132.1, 0.0])
    before = predict(np.array([1.677, -0.299, 0.242]), np.array([-3.6, 0.708, 2.6]), spin, horizon=1.0)
    assert before.bounce_pos[0] < 0
    k = int(np.searchsorted(before.times, before.bounce_t)) + 2  # two samples after the first bounce
    t1 = float(before.times[k])
    after = predict(before.samples[k], before.sample_vel[k], 0.8 * spin, t=t1, horizon=0.8)
    assert after.bounce_pos[0] < 0 < after.bounce_t - t1  # the second bounce, still on the robot's half
    planner = HitPlanner(SPEC, region=hitting_region(SPEC))
    assert not planner.bounced(before)
    assert planner.bounced(after)
    window, _ = hittable_window(after, t1, bounced=True)
    assert window.any() and np.all(after.times[window] < after.bounce_t)
    naive, _ = hittable_window(after, t1)  # without that knowledge: the ball after its second bounce
    assert np.all(after.times[naive] > after.bounce_t)
    planner.reset()
    assert not planner.bounced(after)  # a planner that never saw the first bounce cannot tell
