"""Tests of robots.watchdog: the Ruckig stop respects the limits and the staleness rules fire."""

import numpy as np
import pytest

import robots
from robots.swing import typical_swing
from robots.trajectory import JointTrajectory
from robots.watchdog import Watchdog, WatchdogConfig, braking_trajectory
from ttbot.errors import ConfigError, RobotError

SPEC = robots.load("kr6")


def test_braking_from_full_speed_stops_within_the_limits():
    """From every joint near full speed (and accelerating), the stop ends at rest, is continuous with
    the start, and never exceeds the speed, acceleration or jerk limits."""
    dq = 0.95 * SPEC.dq_max * np.array([1, -1, 1, -1, 1, -1])
    ddq = 0.5 * SPEC.ddq_max
    stop = braking_trajectory(SPEC, 1.0, SPEC.q_ready, dq, ddq, sample_dt_s=0.001)
    np.testing.assert_allclose(stop.q[0], SPEC.q_ready, atol=1e-12)
    np.testing.assert_allclose(stop.dq[0], dq, atol=1e-9)
    np.testing.assert_allclose(stop.dq[-1], 0.0, atol=1e-9)
    assert np.all(np.abs(stop.dq) <= SPEC.dq_max * (1 + 1e-9))
    assert np.all(np.abs(stop.ddq) <= SPEC.ddq_max * (1 + 1e-9))
    jerk = np.diff(stop.ddq, axis=0) / np.diff(stop.times)[:, None]
    assert np.all(np.abs(jerk) <= SPEC.dddq_max * (1 + 1e-6))
    assert stop.t0 == 1.0 and stop.duration < 0.2  # full speed to rest in a fifth of a second
    print(
        f"stop from 95 % speed: {stop.duration * 1000:.0f} ms, {np.abs(stop.q[-1] - stop.q[0]).max():.3f} rad"
    )


def test_braking_refuses_a_non_finite_state():
    """A NaN in the state to brake from raises RobotError instead of producing a NaN trajectory."""
    dq = np.zeros(6)
    dq[2] = np.nan
    with pytest.raises(RobotError, match="non-finite"):
        braking_trajectory(SPEC, 0.0, SPEC.q_ready, dq, np.zeros(6))


def test_trajectory_that_runs_out_while_moving_is_stale():
    """Past the end of a trajectory whose last sample moves, commands are stale; at rest they are not."""
    wd = Watchdog()
    traj = typical_swing(SPEC)  # ends at hitting speed
    wd.command(0.0)
    wd.state(traj.t_end + 0.01)
    assert wd.stale(traj.t_end - 0.01, traj, traj.dq[-1]) is None
    assert "ended" in wd.stale(traj.t_end + 0.01, traj, traj.dq[-1])
    assert wd.stale(traj.t_end + 0.01, traj, np.zeros(6)) is None


def test_silence_while_moving_and_old_state_are_stale():
    """No command for longer than the timeout while moving, or a state older than its timeout, is stale."""
    wd = Watchdog(WatchdogConfig(command_timeout_s=0.5, state_timeout_s=0.05))
    moving = np.full(6, 0.1)
    wd.command(0.0)
    wd.state(0.6)
    assert "no command for 0.600 s" in wd.stale(0.6, None, moving)
    assert wd.stale(0.6, None, np.zeros(6)) is None
    wd.state(0.5)
    assert "state stale" in wd.stale(0.6, None, np.zeros(6))


def test_config_validates_itself():
    """A non-positive timeout raises ConfigError naming the field."""
    with pytest.raises(ConfigError, match="command_timeout_s"):
        WatchdogConfig(command_timeout_s=0.0)


def test_a_long_stroke_that_ends_at_rest_is_not_cut_by_its_own_silence():
    """A 1.5 s motion (longer than the 1 s the timeout once was, as the planner's longest strokes are)
    that ends at rest, sent once: under the default rules it is never stale, to its end and after."""
    wd = Watchdog()
    times = np.linspace(0.0, 1.5, 301)
    s = times / 1.5
    shape, rate = 3 * s**2 - 2 * s**3, (6 * s - 6 * s**2) / 1.5  # rest to rest
    step = np.full(SPEC.nq, 0.5)
    traj = JointTrajectory(
        t0=0.0, names=SPEC.joint_names, times=times, q=SPEC.q_ready + shape[:, None] * step,
        dq=rate[:, None] * step, ddq=np.zeros((times.size, SPEC.nq)),
    )  # fmt: skip
    wd.command(0.0)
    for t in np.arange(0.0, 1.6, 0.01):
        wd.state(t)
        assert wd.stale(t, traj, traj.sample(t)[1]) is None, t
