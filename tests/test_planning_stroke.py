"""Tests of planning.stroke: one hit candidate to a checked swing, the safety layer's verdict as a
planning failure, and the ball's spin at the hit."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from predictions import physics_prediction as predict

import robots
from planning.config import HitPlannerConfig
from planning.hit_point import candidates
from planning.keep_out import table_keep_out
from planning.motion import TooSlow
from planning.region import hitting_region
from planning.result import STAGES, NotInTime, SafetyRejected, Stopwatch
from planning.stroke import StartState, StrokePlanner, spin_at
from prediction.physics import DEFAULT
from robots.safety import KeepOutBox, SafetyConfig, SafetyLayer
from ttbot.errors import PlanningError

SPEC = robots.load("kr6")
TARGET = np.array([0.9, 0.0])
REST = StartState(0.0, SPEC.q_ready, np.zeros(SPEC.nq), np.zeros(SPEC.nq))


@pytest.fixture(scope="module")
def case():  # noqa: ANN201
    """A central incoming ball and its best hit candidate from the ready pose."""
    pred = predict(np.array([1.2, 0.0, 0.25]), np.array([-5.5, 0.0, 1.5]), np.array([0.0, -60.0, 0.0]))
    region = hitting_region(SPEC)
    cands, why = candidates(pred, 0.0, SPEC.q_ready, SPEC.dq_max, region, HitPlannerConfig().hit)
    assert cands, why
    return pred, cands[0]


def _plan(config: HitPlannerConfig, case):  # noqa: ANN001, ANN202
    pred, cand = case
    watch = Stopwatch(*STAGES)
    return StrokePlanner(SPEC, config).plan(cand, pred, TARGET, REST, watch), watch.seconds


def test_a_candidate_gives_a_swing_through_its_hit_state_that_passes_the_margin(case) -> None:  # noqa: ANN001
    """The swing reaches the planned hit state at the candidate's time, and passes the safety layer
    with the planner's margin around the arm (so the drivers' layer, without it, accepts it too)."""
    cfg = HitPlannerConfig()
    stroke, timings = _plan(cfg, case)
    traj = stroke.trajectory
    assert stroke.hit_t == pytest.approx(case[1].t) and stroke.note == ""
    q, dq, _ = traj.sample(stroke.hit_t)
    np.testing.assert_allclose(q, stroke.pose.q, atol=1e-6)
    np.testing.assert_allclose(dq, stroke.velocity.dq, atol=1e-6)
    SafetyLayer(SPEC, cfg.safety, margin_m=cfg.safety_margin_m).check(traj)
    assert all(timings[k] > 0 for k in ("aim", "ik", "velocity", "motion", "check"))


def test_a_keep_out_box_on_the_way_fails_the_candidate_as_a_safety_rejection(case) -> None:  # noqa: ANN001
    """A keep-out box around the racket's path early in the approach makes the safety layer reject
    the swing, and the stroke reports it as a planning failure naming the zone."""
    stroke, _ = _plan(HitPlannerConfig(), case)
    traj = stroke.trajectory
    q_early = traj.positions(np.array([traj.t0 + 0.3 * (stroke.hit_t - traj.t0)]))
    centre = StrokePlanner(SPEC, HitPlannerConfig()).kinematics.racket_pose(q_early[0])[0]
    box = KeepOutBox(name="camera", lo=tuple(centre - 0.03), hi=tuple(centre + 0.03))
    blocked = HitPlannerConfig(safety=SafetyConfig(keep_out=(*table_keep_out(), box)))
    with pytest.raises(SafetyRejected, match="safety layer: keep-out: .* enters the camera zone"):
        _plan(blocked, case)


def test_spin_decays_before_the_bounce_and_turns_at_it(case) -> None:  # noqa: ANN001
    """Before the predicted bounce the spin is the estimate's, decayed exponentially; after it, the
    bounce has changed it beyond that decay (the topspin of a backspin ball's bounce)."""
    pred, _ = case
    w0, k = pred.state.spin, DEFAULT.k_spin_decay
    t_before, t_after = 0.5 * pred.bounce_t, pred.bounce_t + 0.05
    np.testing.assert_allclose(spin_at(pred, t_before), w0 * math.exp(-k * t_before), rtol=1e-12)
    decayed = w0 * math.exp(-k * t_after)
    assert np.linalg.norm(spin_at(pred, t_after) - decayed) > 1.0


def test_the_check_grows_the_arm_by_the_configured_margin(case) -> None:  # noqa: ANN001
    """The margin changes the check, not the swing: with a margin just below the swing's smallest
    clearance to the keep-out boxes (at the check's instants, per axis as the boxes are grown) the
    swing passes, just above it the candidate fails on the safety layer. (The table's box is raised
    12 cm here, so that the racket passes within the margins the config allows.)"""
    boxes = table_keep_out()
    raised = dataclasses.replace(boxes[0], hi=(*boxes[0].hi[:2], 0.12))
    safety = SafetyConfig(keep_out=(raised, *boxes[1:]))
    traj = _plan(HitPlannerConfig(safety=safety, safety_margin_m=0.0), case)[0].trajectory
    layer = SafetyLayer(SPEC, safety)
    _, qs = layer._collision_samples(traj, traj.t0)
    centres, radii = layer.kinematics.sphere_centres(qs), layer.kinematics.spheres.radii
    lo = np.array([b.lo for b in safety.keep_out])[None, None]
    hi = np.array([b.hi for b in safety.keep_out])[None, None]
    p = centres[:, :, None, :]
    gap = np.max(np.maximum(lo - p, p - hi), axis=3) - radii[None, :, None]  # (T, N, K)
    least = float(gap.min())
    assert 2e-3 < least < 0.1
    ok, _ = _plan(HitPlannerConfig(safety=safety, safety_margin_m=least - 1e-3), case)
    np.testing.assert_array_equal(ok.trajectory.q, traj.q)
    with pytest.raises(PlanningError, match="safety layer: keep-out"):
        _plan(HitPlannerConfig(safety=safety, safety_margin_m=least + 1e-3), case)


def test_failures_are_typed_by_the_stage_that_stopped_them(case) -> None:  # noqa: ANN001
    """A hit 60 ms away, from rest, is refused as out of time: by the quick test (`NotInTime`) or by
    Ruckig (`TooSlow`), planning failures the planner's retries tell apart by type (a keep-out box on
    the path is a `SafetyRejected`, above)."""
    pred, cand = case
    soon = dataclasses.replace(cand, t=0.06, slack_s=0.0)
    with pytest.raises((NotInTime, TooSlow)) as info:
        StrokePlanner(SPEC, HitPlannerConfig()).plan(soon, pred, TARGET, REST, Stopwatch())
    assert isinstance(info.value, PlanningError) and "too slow" in str(info.value)
