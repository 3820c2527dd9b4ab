"""Tests of robots.commander: precedence of e-stop, watchdog stop, stop and trajectories."""

import numpy as np
import pytest

import robots
from robots.commander import Commander
from robots.safety import SafetyLayer
from robots.swing import typical_swing
from robots.trajectory import JointState
from ttbot.errors import RobotError, SafetyViolation

SPEC = robots.load("kr6")


def _follow(cmd, t):
    """The state of an arm that tracks the reference perfectly, at time t."""
    q, dq, _ = cmd._ref
    return JointState(t=t, names=SPEC.joint_names, q=q, dq=dq)


def _run(cmd, t0, t1, dt=0.001):
    t = t0
    refs = []
    while t < t1:
        refs.append(cmd.reference(t, _follow(cmd, t)))
        t += dt
    return refs


def _start():
    cmd = Commander(SPEC)
    cmd.reset(JointState(t=0.0, names=SPEC.joint_names, q=SPEC.q_ready, dq=np.zeros(6)))
    return cmd


def test_accepted_trajectory_is_followed_then_held():
    """The reference follows an accepted trajectory; a trajectory ending at rest ends in "hold"."""
    cmd = _start()
    traj = robots.swing.swing(SPEC, SPEC.q_ready, SPEC.q_ready + 0.3, t0=0.0)
    cmd.submit(traj, _follow(cmd, 0.0))
    assert cmd.status.mode == "tracking"
    q, _, _ = cmd.reference(0.1, _follow(cmd, 0.1))
    np.testing.assert_allclose(q, traj.sample(0.1)[0])
    _run(cmd, 0.1, traj.t_end + 0.01)
    assert cmd.status.mode == "hold" and cmd.status.reason == "trajectory finished"
    np.testing.assert_allclose(cmd._ref[0], SPEC.q_ready + 0.3, atol=1e-12)
    assert cmd.status.accepted == 1


def test_estop_wins_over_everything():
    """After an e-stop the arm brakes to rest, every command is refused, stop() changes nothing, the
    watchdog cannot take over, and the e-stop can only be released at rest."""
    cmd = _start()
    cmd.submit(typical_swing(SPEC, t0=0.0), _follow(cmd, 0.0))
    _run(cmd, 0.0, 0.15)
    cmd.estop(0.15)
    assert cmd.status.mode == "estop"
    with pytest.raises(SafetyViolation, match="e-stop engaged"):
        cmd.submit(typical_swing(SPEC, t0=0.151), _follow(cmd, 0.151))
    with pytest.raises(RobotError, match="still braking"):
        cmd.release_estop(0.151)
    cmd.stop(0.152)
    refs = _run(cmd, 0.152, 1.5)
    assert cmd.status.mode == "estop" and cmd.status.rejected == 1
    dq = np.array([r[1] for r in refs])
    assert np.all(np.abs(dq) <= SPEC.dq_max * (1 + 1e-9))
    np.testing.assert_allclose(dq[-1], 0.0, atol=1e-12)
    cmd.release_estop(1.5)
    assert cmd.status.mode == "hold"


def test_stop_brakes_and_later_commands_are_accepted():
    """stop() during a swing brakes to rest ("stopping" then "hold"); a new command is then accepted."""
    cmd = _start()
    cmd.submit(typical_swing(SPEC, t0=0.0), _follow(cmd, 0.0))
    _run(cmd, 0.0, 0.1)
    cmd.stop(0.1)
    assert cmd.status.mode == "stopping"
    _run(cmd, 0.1, 0.6)
    assert cmd.status.mode == "hold"
    q_now = cmd._ref[0]
    cmd.submit(robots.swing.swing(SPEC, q_now, SPEC.q_ready, t0=0.6), _follow(cmd, 0.6))
    assert cmd.status.mode == "tracking"


def test_watchdog_stop_says_why():
    """A trajectory that ends at speed triggers the watchdog's stop, whose reason says the commands
    went stale; the reference then comes to rest."""
    cmd = _start()
    traj = typical_swing(SPEC, t0=0.0)
    cmd.submit(traj, _follow(cmd, 0.0))
    _run(cmd, 0.0, traj.t_end + 0.002)
    assert cmd.status.mode == "stopping" and "commands stale" in cmd.status.reason
    _run(cmd, traj.t_end + 0.002, traj.t_end + 0.5)
    assert cmd.status.mode == "hold"
    np.testing.assert_allclose(cmd._ref[1], 0.0, atol=1e-12)


def test_a_trajectory_checked_off_the_loop_is_accepted_after_its_start_check():
    """A trajectory the commander's safety layer checked (`check_path`) is accepted once its start
    matches the state; it is refused, and counted, when it starts far from the arm, when it was
    checked from later than now, or under the e-stop; `reject` counts a refusal made elsewhere."""
    cmd = _start()
    far = cmd.safety.check_path(typical_swing(SPEC, t0=0.0), 0.0)
    moved = JointState(t=0.0, names=SPEC.joint_names, q=SPEC.q_ready + 0.5, dq=np.zeros(6))
    with pytest.raises(SafetyViolation, match="starts far"):
        cmd.submit_checked(far, moved)
    with pytest.raises(SafetyViolation, match="later than now"):
        cmd.submit_checked(cmd.safety.check_path(typical_swing(SPEC, t0=0.0), 0.05), _follow(cmd, 0.0))
    cmd.reject()
    assert (cmd.status.rejected, cmd.status.accepted) == (3, 0)
    cmd.submit_checked(cmd.safety.check_path(typical_swing(SPEC, t0=0.0), 0.0), _follow(cmd, 0.001))
    assert cmd.status.mode == "tracking" and cmd.status.accepted == 1
    cmd.estop(0.002)
    with pytest.raises(SafetyViolation, match="e-stop engaged"):
        cmd.submit_checked(cmd.safety.check_path(typical_swing(SPEC, t0=0.0), 0.002), _follow(cmd, 0.003))
    assert cmd.status.rejected == 4


def test_only_the_commanders_own_safety_layer_vouches_for_a_trajectory():
    """A trajectory checked by another safety layer (other rules) is a programming error, refused."""
    cmd = _start()
    other = SafetyLayer(SPEC).check_path(typical_swing(SPEC, t0=0.0), 0.0)
    with pytest.raises(RobotError, match="another safety layer"):
        cmd.submit_checked(other, _follow(cmd, 0.0))
