"""Tests of robots.trajectory: JointTrajectory's sampling."""

from __future__ import annotations

import numpy as np
import pytest

import robots
from robots.swing import typical_swing
from robots.trajectory import JointState, JointTrajectory
from ttbot.errors import RobotError

SPEC = robots.load("kr6")


def test_positions_are_the_samples_at_many_times() -> None:
    """`positions` equals `sample`'s positions at random times, before the start and after the end
    included (held there)."""
    traj = typical_swing(SPEC, t0=1.0)
    t = np.random.default_rng(1).uniform(0.9, traj.t_end + 0.1, 200)
    np.testing.assert_allclose(traj.positions(t), np.array([traj.sample(float(s))[0] for s in t]), atol=1e-12)
    assert np.array_equal(traj.positions(np.array([0.0, 99.0])), traj.q[[0, -1]])


def test_sampled_velocity_is_the_derivative_of_the_position() -> None:
    """Between samples, the interpolated velocity is the time derivative of the interpolated position."""
    traj = typical_swing(SPEC)
    h = 1e-6
    for t in np.random.default_rng(2).uniform(0.0, traj.duration, 20):
        q_plus, q_minus = traj.sample(t + h)[0], traj.sample(t - h)[0]
        np.testing.assert_allclose((q_plus - q_minus) / (2 * h), traj.sample(t)[1], atol=1e-5)


def test_values_are_read_only_and_shapes_checked() -> None:
    """A trajectory's arrays are read-only copies; a wrong shape or non-increasing times are refused."""
    q = np.zeros((2, 6))
    traj = JointTrajectory(0.0, SPEC.joint_names, np.array([0.0, 0.1]), q, q, q)
    q[0, 0] = 1.0
    assert traj.q[0, 0] == 0.0
    with pytest.raises(ValueError):
        traj.q[0, 0] = 1.0
    with pytest.raises(RobotError, match="strictly increasing"):
        JointTrajectory(0.0, SPEC.joint_names, np.array([0.0, 0.0]), q, q, q)
    with pytest.raises(RobotError, match="shape"):
        JointState(0.0, SPEC.joint_names, np.zeros(5), np.zeros(6))


def test_path_extremes_bound_the_densely_sampled_path() -> None:
    """On random sparse trajectories (samples up to 0.5 s apart, speeds up to 5 rad/s) the exact
    extremes of each segment hold every densely sampled point of the path and are reached by it, and
    they lie on the path at the times they name."""
    rng = np.random.default_rng(3)
    for _ in range(5):
        k = 6
        times = np.concatenate([[0.0], np.cumsum(rng.uniform(0.01, 0.5, k - 1))])
        q, dq = rng.uniform(-2, 2, (k, 6)), rng.uniform(-5, 5, (k, 6))
        traj = JointTrajectory(1.0, SPEC.joint_names, times, q, dq, np.zeros((k, 6)))
        ext = traj.path_extremes
        for i in range(k - 1):
            t = traj.t0 + np.linspace(times[i], times[i + 1], 20001)
            dense = traj.positions(t)
            speed = np.abs(np.array([traj.sample(float(s))[1] for s in t[::20]]))
            assert np.all(dense <= ext.q_high[i] + 1e-12) and np.all(dense >= ext.q_low[i] - 1e-12)
            np.testing.assert_allclose(dense.max(axis=0), ext.q_high[i], atol=1e-7)
            np.testing.assert_allclose(dense.min(axis=0), ext.q_low[i], atol=1e-7)
            assert np.all(speed <= ext.speed[i] + 1e-9)
            np.testing.assert_allclose(speed.max(axis=0), ext.speed[i], rtol=1e-4)
        on_path = traj.positions(traj.t0 + ext.t_high[:, 0])[:, 0]
        np.testing.assert_allclose(on_path, ext.q_high[:, 0], atol=1e-12)


def test_path_extremes_of_degenerate_and_enormous_segments() -> None:
    """A segment at rest has its position as both extremes and no speed; a straight one (a constant
    speed) its end positions and that speed; one lasting 1e300 s with a small end speed still shows
    its enormous excursion (nothing overflows into NaN)."""
    z = np.zeros((2, 6))
    rest = JointTrajectory(0.0, SPEC.joint_names, np.array([0.0, 600.0]), np.ones((2, 6)), z, z)
    assert np.all(rest.path_extremes.q_low == 1.0) and np.all(rest.path_extremes.speed == 0.0)
    line = JointTrajectory(0.0, SPEC.joint_names, np.array([0.0, 2.0]), np.array([[0.0] * 6, [1.0] * 6]),
                           np.full((2, 6), 0.5), z)  # fmt: skip
    np.testing.assert_allclose(line.path_extremes.q_high, 1.0)
    np.testing.assert_allclose(line.path_extremes.speed, 0.5)
    huge = JointTrajectory(0.0, SPEC.joint_names, np.array([0.0, 1e300]), z, np.full((2, 6), 1e-3), z)
    assert np.all(np.isfinite(huge.path_extremes.q_high)) and np.all(huge.path_extremes.q_high > 1e290)


def test_sample_times_start_at_zero() -> None:
    """Sample times are relative to t0: a first sample at another time is refused."""
    q = np.zeros((2, 6))
    with pytest.raises(RobotError, match="start at 0"):
        JointTrajectory(0.0, SPEC.joint_names, np.array([-1.0, 0.1]), q, q, q)
