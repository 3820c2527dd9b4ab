"""Tests of planning.ik: the racket-pose IK and hit-velocity QPs (OSQP on Pinocchio Jacobians)."""

from __future__ import annotations

import numpy as np
import pytest

import robots
from planning.ik import IKConfig, RacketIK
from planning.region import hitting_region
from ttbot.errors import ConfigError


@pytest.fixture(scope="module")
def ik() -> RacketIK:
    return RacketIK(robots.load("kr6"))


def test_ik_reaches_random_reachable_racket_poses(ik: RacketIK) -> None:
    """Racket poses of random configurations around the ready pose (blade facing the opponent) are
    reached from the region's seed or the ready pose, within the position limits."""
    spec = ik.spec
    region = hitting_region(spec)
    rng = np.random.default_rng(0)
    tried = reached = 0
    while tried < 30:
        q_true = np.clip(spec.q_ready + rng.uniform(-0.6, 0.6, spec.nq), spec.q_min, spec.q_max)
        p, rot = ik.racket_pose(q_true)
        if rot[0, 2] < 0.5 or p[2] < 0.1 or not region.contains(p)[0]:
            continue
        tried += 1
        for seed in (spec.q_ready, region.seed(p)):
            assert seed is not None
            sol = ik.solve_pose(p, rot[:, 2], seed)
            if sol.reached:
                break
        reached += sol.reached
        if sol.reached:
            p2, rot2 = ik.racket_pose(sol.q)
            assert np.linalg.norm(p2 - p) < ik.config.position_tolerance_m
            assert np.arccos(np.clip(rot2[:, 2] @ rot[:, 2], -1, 1)) < ik.config.normal_tolerance_rad
            assert np.all(sol.q >= spec.q_min) and np.all(sol.q <= spec.q_max)
    assert reached >= 28


def test_ik_keeps_the_racket_above_the_table(ik: RacketIK) -> None:
    """A vertical blade 5 cm above the table surface would put a rim point into the table whatever its
    rotation about the normal: the IK does not report it reached; 25 cm up it does."""
    spec = ik.spec
    normal = np.array([1.0, 0.0, 0.0])
    low = ik.solve_pose(np.array([-1.25, 0.0, 0.05]), normal, spec.q_ready)
    assert not low.reached
    high = ik.solve_pose(np.array([-1.25, 0.0, 0.25]), normal, spec.q_ready)
    assert high.reached


def test_hit_velocity_gives_the_racket_velocity(ik: RacketIK) -> None:
    """The joint velocity of the velocity QP moves the racket centre at the asked velocity (checked by
    finite differences of the forward kinematics), within the speed limits."""
    spec = ik.spec
    q = spec.q_ready
    v = np.array([1.5, 0.3, 0.4])
    sol = ik.solve_velocity(q, v)
    assert sol.ok
    h = 1e-6
    p0, _ = ik.racket_pose(q)
    p1, _ = ik.racket_pose(q + h * sol.dq)
    assert np.allclose((p1 - p0) / h, v, atol=ik.config.velocity_tolerance_mps)
    assert np.all(np.abs(sol.dq) <= spec.dq_max * ik.config.velocity_fraction + 1e-9)


def test_too_fast_racket_is_refused(ik: RacketIK) -> None:
    """A racket speed beyond what the speed limits allow is reported as not reached."""
    sol = ik.solve_velocity(ik.spec.q_ready, np.array([40.0, 0.0, 0.0]))
    assert not sol.ok
    assert sol.velocity_error_mps > 1.0


def test_ik_config_validates() -> None:
    """A velocity fraction above 1 is a configuration error naming the field."""
    with pytest.raises(ConfigError, match="velocity_fraction"):
        IKConfig(velocity_fraction=1.5)


def test_qp_step_equals_osqp_with_and_without_active_constraints() -> None:
    """The QP step (unconstrained minimiser when it is feasible, else OSQP) gives OSQP's own solution,
    both when the bounds are loose and when they bind; and OSQP is called only in the second case."""
    import osqp
    from scipy import sparse

    from planning.ik import _QP

    rng = np.random.default_rng(4)
    n, m = 6, 9
    for bound in (1e4, 0.05):  # loose: no constraint active; tight: the box binds
        qp = _QP(n, m)
        for _ in range(20):
            g = rng.normal(size=(n, n))
            p = g @ g.T + 0.1 * np.eye(n)
            q = rng.normal(size=n)
            a = np.vstack([np.eye(n), rng.normal(size=(m - n, n))])
            lo, hi = -bound * np.ones(m), bound * np.ones(m)
            got = qp.solve(p, q, a, lo, hi)
            ref = osqp.OSQP()
            ref.setup(sparse.csc_matrix(np.triu(p)), q, sparse.csc_matrix(a), lo, hi, verbose=False,
                      eps_abs=1e-9, eps_rel=1e-9, max_iter=20000, polishing=True)  # fmt: skip
            want = ref.solve(raise_error=True).x
            assert got is not None
            np.testing.assert_allclose(got, want, atol=2e-4)
        if bound > 1:
            assert qp.osqp_solves == 0 and qp.shortcuts == 20
        else:
            assert qp.osqp_solves > 0
