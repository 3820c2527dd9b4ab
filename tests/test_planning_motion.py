"""Tests of planning.motion: the Ruckig approach, follow-through and return."""

from __future__ import annotations

import numpy as np
import pytest

import robots
from planning.motion import TooSlow, approach, fastest_s, swing

SPEC = robots.load("kr6")
N = SPEC.nq


def _hit_state(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    q_hit = SPEC.q_ready + rng.uniform(-0.4, 0.4, N)
    dq_hit = rng.uniform(-0.5, 0.5, N) * SPEC.dq_max
    return q_hit, dq_hit


def test_swing_meets_the_hit_state_at_the_hit_time() -> None:
    """The sampled trajectory passes the hit position and velocity at the hit instant to 1e-6."""
    rng = np.random.default_rng(0)
    for _ in range(10):
        q_hit, dq_hit = _hit_state(rng)
        sw = swing(SPEC, 5.0, SPEC.q_ready, np.zeros(N), np.zeros(N), q_hit, dq_hit, 0.6)
        assert sw.hit_s == pytest.approx(0.6, abs=1e-9)
        traj = sw.trajectory(SPEC.joint_names, 0.002)
        k = int(np.argmin(np.abs(traj.times - 0.6)))
        assert traj.times[k] == pytest.approx(0.6, abs=1e-12)
        assert np.allclose(traj.q[k], q_hit, atol=1e-6)
        assert np.allclose(traj.dq[k], dq_hit, atol=1e-6)
        q, dq, _ = traj.sample(5.6)
        assert np.allclose(q, q_hit, atol=1e-6) and np.allclose(dq, dq_hit, atol=1e-6)


def test_swing_ends_at_rest_in_the_ready_pose_within_limits() -> None:
    """After the follow-through the arm is back at rest in the ready pose; no sample exceeds the
    speed or acceleration limits."""
    q_hit, dq_hit = _hit_state(np.random.default_rng(1))
    traj = swing(SPEC, 0.0, SPEC.q_ready, np.zeros(N), np.zeros(N), q_hit, dq_hit, 0.5).trajectory(
        SPEC.joint_names
    )
    assert np.allclose(traj.q[-1], SPEC.q_ready, atol=1e-6)
    assert np.allclose(traj.dq[-1], 0.0, atol=1e-6)
    assert np.all(np.abs(traj.dq) <= SPEC.dq_max * (1 + 1e-9))
    assert np.all(np.abs(traj.ddq) <= SPEC.ddq_max * (1 + 1e-9))
    assert np.all(np.diff(traj.times) > 0)


def test_swing_starts_from_a_moving_state() -> None:
    """A swing from a moving state (q, dq, ddq) starts exactly there (continuity for re-plans)."""
    rng = np.random.default_rng(2)
    q0 = SPEC.q_ready + rng.uniform(-0.2, 0.2, N)
    dq0 = rng.uniform(-0.3, 0.3, N) * SPEC.dq_max
    ddq0 = rng.uniform(-0.2, 0.2, N) * SPEC.ddq_max
    q_hit, dq_hit = _hit_state(rng)
    traj = swing(SPEC, 1.0, q0, dq0, ddq0, q_hit, dq_hit, 0.7).trajectory(SPEC.joint_names)
    assert np.allclose(traj.q[0], q0) and np.allclose(traj.dq[0], dq0) and np.allclose(traj.ddq[0], ddq0)


def test_a_hit_too_soon_is_too_slow() -> None:
    """When the hit is sooner than the fastest motion, the approach fails with both durations."""
    q_hit = SPEC.q_ready + 1.0
    t_fast = fastest_s(SPEC, SPEC.q_ready, np.zeros(N), np.zeros(N), q_hit)
    with pytest.raises(TooSlow) as exc:
        approach(SPEC, SPEC.q_ready, np.zeros(N), np.zeros(N), q_hit, np.zeros(N), 0.5 * t_fast)
    assert exc.value.fastest_s == pytest.approx(t_fast, rel=1e-6)
    assert "too slow" in str(exc.value)


def test_swing_may_still_accelerate_at_contact() -> None:
    """With a hit acceleration (along the hit velocity, within half the limit) the approach meets the
    hit position, velocity and acceleration, and every sample stays within the limits."""
    from planning.motion import hit_acceleration

    rng = np.random.default_rng(3)
    q_hit, _ = _hit_state(rng)
    dq_hit = 0.4 * SPEC.dq_max * np.sign(q_hit - SPEC.q_ready)
    ddq_hit = hit_acceleration(SPEC, dq_hit, 0.5)
    assert np.all(np.abs(ddq_hit) <= 0.5 * SPEC.ddq_max + 1e-12)
    assert np.all(ddq_hit * dq_hit >= 0)
    sw = swing(SPEC, 0.0, SPEC.q_ready, np.zeros(N), np.zeros(N), q_hit, dq_hit, 0.6, ddq_hit=ddq_hit)
    q, dq, ddq = sw.approach.at_time(0.6)  # type: ignore[attr-defined]
    assert np.allclose(q, q_hit, atol=1e-6) and np.allclose(dq, dq_hit, atol=1e-6)
    assert np.allclose(ddq, ddq_hit, atol=1e-6)
    traj = sw.trajectory(SPEC.joint_names)
    assert np.all(np.abs(traj.dq) <= SPEC.dq_max * (1 + 1e-9))
    assert np.all(np.abs(traj.ddq) <= SPEC.ddq_max * (1 + 1e-9))


def test_vectorised_sampling_equals_ruckig() -> None:
    """Sampling the phases' polynomials at once gives Ruckig's own `at_time` states (1e-9)."""
    from planning.motion import _sample

    rng = np.random.default_rng(4)
    for _ in range(5):
        q0 = SPEC.q_ready + rng.uniform(-0.2, 0.2, N)
        dq0 = rng.uniform(-0.3, 0.3, N) * SPEC.dq_max
        q_hit, dq_hit = _hit_state(rng)
        sw = swing(SPEC, 0.0, q0, dq0, np.zeros(N), q_hit, dq_hit, 0.6)
        trajs = [sw.approach, sw.follow, sw.back]
        grids = [np.linspace(0.0, float(tr.duration), 97 + k) for k, tr in enumerate(trajs)]  # type: ignore[attr-defined]
        q, dq, ddq = _sample(trajs, grids)
        ref = np.concatenate(
            [[tr.at_time(float(s)) for s in g] for tr, g in zip(trajs, grids, strict=True)]  # type: ignore[attr-defined]
        )
        assert q.shape == (sum(g.size for g in grids), N)
        assert np.allclose(q, ref[:, 0], atol=1e-9)
        assert np.allclose(dq, ref[:, 1], atol=1e-9)
        assert np.allclose(ddq, ref[:, 2], atol=1e-7)
