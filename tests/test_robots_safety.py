"""Tests of robots.safety: every kind of unsafe trajectory is rejected with its reason; safe ones pass;
the keep-out boxes are configuration; the margin grows the spheres; the linearised rule for the IK."""

import dataclasses

import numpy as np
import pytest

import robots
from robots.safety import KeepOutBox, SafetyConfig, SafetyLayer, lowest_heights
from robots.spec import pose
from robots.swing import swing, typical_swing
from robots.trajectory import JointState, JointTrajectory
from ttbot.errors import ConfigError, SafetyViolation

SPEC = robots.load("kr6")
# the table, a floor layer and the net as keep-out boxes (world frame [m]; the integration builds its
# own from the table's dimensions, planning.keep_out)
BOXES = (
    KeepOutBox(name="table", lo=(-1.37, -0.7625, -0.76), hi=(1.37, 0.7625, 0.0)),
    KeepOutBox(name="floor", lo=(-20.0, -20.0, -1.76), hi=(20.0, 20.0, -0.66)),
    KeepOutBox(name="net", lo=(-0.02, -0.915, -0.76), hi=(0.02, 0.915, 0.1525)),
)
TABLE = SafetyConfig(keep_out=BOXES)


def _rest(q, t=0.0):
    return JointState(t=t, names=SPEC.joint_names, q=q, dq=np.zeros(SPEC.nq))


def _edit(traj, **arrays):
    fields = {f: getattr(traj, f) for f in ("t0", "names", "times", "q", "dq", "ddq")}
    for k, v in arrays.items():
        fields[k] = v
    return JointTrajectory(**fields)


def _find_pose(layer, zone, seed=0, a1=None):
    """A configuration within the limits (A1 within `a1` if given) whose first violation is `zone`."""
    rng = np.random.default_rng(seed)
    lo, hi = layer.spec.q_min.copy(), layer.spec.q_max.copy()
    if a1 is not None:
        lo[0], hi[0] = a1
    for _ in range(20000):
        q = rng.uniform(lo, hi)
        try:
            layer.check_pose(q)
        except SafetyViolation as exc:
            if f"the {zone} zone" in exc.reason:
                return q
    raise AssertionError(f"no pose found in the {zone} zone")


def test_typical_swing_from_the_current_state_passes():
    """A jerk-limited swing within all limits, starting at the arm's state, is accepted."""
    SafetyLayer(SPEC, TABLE).check(typical_swing(SPEC), _rest(SPEC.q_ready))


def test_position_limit_breach_is_rejected_naming_the_joint():
    """A sample beyond a joint's upper position limit is rejected, naming that joint."""
    traj = typical_swing(SPEC)
    q = traj.q.copy()
    q[-1, 2] = SPEC.q_max[2] + 0.01
    with pytest.raises(SafetyViolation, match="joint_a3 is above its upper position limit"):
        SafetyLayer(SPEC, TABLE).check(_edit(traj, q=q))


def test_speed_limit_breach_is_rejected():
    """A sample 1 % over a joint's speed limit is rejected as a speed-limit breach."""
    traj = typical_swing(SPEC)
    dq = traj.dq.copy()
    dq[10, 0] = -1.01 * SPEC.dq_max[0]
    with pytest.raises(SafetyViolation, match="joint_a1 is over its speed limit"):
        SafetyLayer(SPEC, TABLE).check(_edit(traj, dq=dq))


def test_acceleration_limit_breach_is_rejected():
    """A sample 1 % over a joint's acceleration limit is rejected as an acceleration-limit breach."""
    traj = typical_swing(SPEC)
    ddq = traj.ddq.copy()
    ddq[5, 4] = 1.01 * SPEC.ddq_max[4]
    with pytest.raises(SafetyViolation, match="joint_a5 is over its acceleration limit"):
        SafetyLayer(SPEC, TABLE).check(_edit(traj, ddq=ddq))


def test_start_far_from_the_current_state_is_rejected():
    """A trajectory whose position (or speed) at the state's time differs beyond tolerance is rejected."""
    layer = SafetyLayer(SPEC, TABLE)
    traj = typical_swing(SPEC)
    away = SPEC.q_ready.copy()
    away[1] += 0.2
    with pytest.raises(SafetyViolation, match="starts far from the current state: joint_a2 position"):
        layer.check(traj, _rest(away))
    moving = JointState(t=0.0, names=SPEC.joint_names, q=SPEC.q_ready, dq=np.full(SPEC.nq, 2.0))
    with pytest.raises(SafetyViolation, match="speed differs"):
        layer.check(traj, moving)


def test_trajectory_that_ended_before_now_is_rejected():
    """A trajectory whose last sample lies before the state's time is rejected."""
    with pytest.raises(SafetyViolation, match="before now"):
        SafetyLayer(SPEC, TABLE).check(typical_swing(SPEC), _rest(SPEC.q_ready, t=5.0))


def test_non_finite_and_foreign_trajectories_are_rejected():
    """NaN or inf in a trajectory, or other joint names, are rejected before anything else."""
    layer = SafetyLayer(SPEC, TABLE)
    traj = typical_swing(SPEC)
    q = traj.q.copy()
    q[3, 1] = np.nan
    with pytest.raises(SafetyViolation, match="q is not finite at sample 3"):
        layer.check(_edit(traj, q=q))
    ddq = traj.ddq.copy()
    ddq[0, 0] = np.inf
    with pytest.raises(SafetyViolation, match="ddq is not finite"):
        layer.check(_edit(traj, ddq=ddq))
    with pytest.raises(SafetyViolation, match="not the robot's"):
        layer.check(_edit(traj, names=tuple(f"j{i}" for i in range(6))))


@pytest.mark.parametrize("zone", ["table", "floor"])
def test_swing_into_a_keep_out_zone_is_rejected(zone):
    """A swing from the ready pose to a pose inside the zone (below the playing surface over the
    table, or near the floor) is rejected, naming the zone."""
    layer = SafetyLayer(SPEC, TABLE)
    # the floor pose is sought with A1 turned away from the table, so the swing meets the floor first
    target = _find_pose(layer, zone, a1=(-0.3, 0.3) if zone == "table" else (2.0, 2.9))
    traj = swing(SPEC, SPEC.q_ready, target)
    with pytest.raises(SafetyViolation, match=f"enters the {zone} zone"):
        layer.check(traj, _rest(SPEC.q_ready))


def test_racket_into_the_net_is_rejected():
    """With the arm placed near the net, a pose that puts the racket into the net is rejected."""
    near = dataclasses.replace(SPEC, base_pose=pose((-0.6, 0.0, -0.16)))
    layer = SafetyLayer(near, TABLE)
    q = _find_pose(layer, "net")
    with pytest.raises(SafetyViolation, match="enters the net zone"):
        layer.check_pose(q)


def test_custom_keep_out_box_around_the_ready_racket_rejects_the_ready_pose():
    """Keep-out boxes are configuration: a box around the ready racket makes the ready pose unsafe."""
    box = KeepOutBox(name="camera", lo=(-1.7, -0.2, 0.2), hi=(-1.4, 0.2, 0.4))
    layer = SafetyLayer(SPEC, SafetyConfig(keep_out=(box,)))
    with pytest.raises(SafetyViolation, match="racket enters the camera zone"):
        layer.check_pose(SPEC.q_ready)


def test_bad_config_is_refused():
    """Inverted boxes and non-positive tolerances raise ConfigError naming the field."""
    with pytest.raises(ConfigError, match="lo"):
        KeepOutBox(name="x", lo=(0, 0, 0), hi=(1, -1, 1))
    with pytest.raises(ConfigError, match="start_tolerance_q"):
        SafetyConfig(start_tolerance_q=0.0)


def test_without_boxes_only_the_limits_apply():
    """The default rules hold no keep-out box: a swing into the table passes them (it is the
    configuration that keeps the arm out), while its limits are still checked."""
    layer = SafetyLayer(SPEC)
    target = _find_pose(SafetyLayer(SPEC, TABLE), "table", a1=(-0.3, 0.3))
    traj = swing(SPEC, SPEC.q_ready, target)
    layer.check(traj, _rest(SPEC.q_ready))
    dq = traj.dq.copy()
    dq[10, 0] = -1.01 * SPEC.dq_max[0]
    with pytest.raises(SafetyViolation, match="joint_a1 is over its speed limit"):
        layer.check(_edit(traj, dq=dq))


def test_the_margin_grows_every_sphere():
    """A box 2 mm in front of the blade centre's sphere does not hold the arm at the ready pose; with
    3 mm of margin around every sphere it does."""
    centres, radii, _ = SafetyLayer(SPEC).spheres(SPEC.q_ready)
    c, r = centres[-1], radii[-1]  # the blade centre
    box = KeepOutBox(name="front", lo=tuple(c + [r + 0.002, -0.01, -0.01]), hi=tuple(c + [0.05, 0.01, 0.01]))
    config = SafetyConfig(keep_out=(box,))
    SafetyLayer(SPEC, config).check_pose(SPEC.q_ready)
    with pytest.raises(SafetyViolation, match="racket enters the front zone"):
        SafetyLayer(SPEC, config, margin_m=0.003).check_pose(SPEC.q_ready)


def test_lowest_heights_are_the_tops_of_the_boxes_under_each_sphere():
    """Over the table a sphere keeps its radius above the surface, beside it above the floor layer,
    over the net above the net; a sphere just beyond the table's edge by less than its radius still
    counts as over it; with no box there is no floor."""
    pts = np.array([[-1.0, 0.0, 0.3], [-1.6, 0.0, 0.3], [0.0, 0.3, 0.3], [-1.37 - 0.05, 0.0, 0.3]])
    radii = np.array([0.01, 0.02, 0.03, 0.06])
    np.testing.assert_allclose(lowest_heights(BOXES, pts, radii), [0.01, -0.64, 0.1825, 0.06])
    assert np.all(lowest_heights((), pts, radii) == -np.inf)


def test_a_sphere_at_its_lowest_height_is_outside_every_box():
    """Random spheres lifted just above their lowest height lie in no keep-out box (the exact check
    agrees with the linearised rule)."""
    rng = np.random.default_rng(0)
    pts = rng.uniform([-2.5, -1.5, -1.0], [2.5, 1.5, 0.5], (500, 3))
    radii = rng.uniform(0.005, 0.1, 500)
    pts[:, 2] = lowest_heights(BOXES, pts, radii) + 1e-6
    lo = np.array([b.lo for b in BOXES])[None] - radii[:, None, None]
    hi = np.array([b.hi for b in BOXES])[None] + radii[:, None, None]
    inside = np.all((pts[:, None] > lo) & (pts[:, None] < hi), axis=2)
    assert not inside.any()


def sparse_over_a6_limit(t0=0.0):
    """From rest at the ready pose: A6 to 0.2 rad below its upper limit at 2 rad/s, a second sample
    there at -2 rad/s 0.5 s later, back to rest at the ready pose; every sample lies within the
    limits, the cubic between the middle two rises h (v0 - v1) / 8 = 0.25 rad, past the limit."""
    a6 = SPEC.q_max[5] - 0.2
    q = np.tile(SPEC.q_ready, (4, 1))
    q[1:3, 5] = a6
    dq = np.zeros((4, SPEC.nq))
    dq[1, 5], dq[2, 5] = 2.0, -2.0
    times = np.array([0.0, 1.0, 1.5, 2.5])
    return JointTrajectory(t0=t0, names=SPEC.joint_names, times=times, q=q, dq=dq, ddq=np.zeros_like(q))


def test_a_sparse_trajectory_crossing_a_limit_between_its_samples_is_rejected():
    """Every sample of the trajectory is within the limits, but the interpolated path the drivers
    follow goes past A6's upper limit between samples 1 and 2: rejected, naming the joint, where
    and how far; the same trajectory 0.1 rad lower passes."""
    traj = sparse_over_a6_limit()
    assert np.all(traj.q <= SPEC.q_max) and np.all(np.abs(traj.dq) <= SPEC.dq_max)
    layer = SafetyLayer(SPEC, TABLE)
    with pytest.raises(
        SafetyViolation,
        match=r"joint_a6 is above its upper position limit between samples 1 and 2, at t = 1\.250 s "
        r"\(6\.1587",
    ):
        layer.check(traj, _rest(SPEC.q_ready))
    lower = traj.q.copy()
    lower[1:3, 5] -= 0.1
    layer.check(_edit(traj, q=lower), _rest(SPEC.q_ready))


def test_a_speed_limit_crossed_between_samples_is_rejected():
    """Two samples at rest 10 ms apart, 0.1 rad apart on A1: the cubic between them peaks at
    1.5 x 0.1 / 0.01 = 15 rad/s, over A1's 6.3 rad/s, although both samples are at rest."""
    q = np.tile(SPEC.q_ready, (2, 1))
    q[1, 0] += 0.1
    z = np.zeros_like(q)
    traj = JointTrajectory(t0=0.0, names=SPEC.joint_names, times=np.array([0.0, 0.01]), q=q, dq=z, ddq=z)
    with pytest.raises(
        SafetyViolation, match=r"joint_a1 is over its speed limit between samples 0 and 1.*15\.0000"
    ):
        SafetyLayer(SPEC, TABLE).check(traj, _rest(SPEC.q_ready))


def test_keep_out_poses_are_spaced_by_motion_not_time():
    """Between consecutive keep-out poses of a swing no joint moves, anywhere on the path, further
    than it would in `collision_check_dt_s` at its speed limit; a trajectory at rest is two poses
    whether it lasts 1 s or 600 s; one moving too far for `max_keep_out_poses` is rejected."""
    layer = SafetyLayer(SPEC, TABLE)
    traj = typical_swing(SPEC)
    times, qs = layer._collision_samples(traj, traj.t0)
    step = SPEC.dq_max * TABLE.collision_check_dt_s
    for a, b, q_a in zip(times[:-1], times[1:], qs[:-1], strict=True):
        between = traj.positions(np.linspace(a, b, 50))
        assert np.all(np.abs(between - q_a) <= step * (1 + 1e-6))
    assert times[0] == traj.t0 and times[-1] == traj.t_end
    for duration in (1.0, 600.0):
        z = np.zeros((2, SPEC.nq))
        rest = JointTrajectory(
            0.0, SPEC.joint_names, np.array([0.0, duration]), np.tile(SPEC.q_ready, (2, 1)), z, z
        )
        assert len(layer._collision_samples(rest, 0.0)[0]) == 2
        layer.check(rest, _rest(SPEC.q_ready))
    few = SafetyLayer(SPEC, dataclasses.replace(TABLE, max_keep_out_poses=10))
    with pytest.raises(SafetyViolation, match="moves too far to check"):
        few.check(traj, _rest(SPEC.q_ready))


def test_check_path_leaves_the_start_to_the_state_of_the_moment():
    """`check_path` accepts a swing whatever the arm's state (the start is not its part) and marks it
    checked from the given time; a path that is unsafe, or over before that time, is rejected."""
    layer = SafetyLayer(SPEC, TABLE)
    checked = layer.check_path(typical_swing(SPEC), 0.1)
    assert checked.t_from == 0.1 and checked.layer is layer
    with pytest.raises(SafetyViolation, match="between samples"):
        layer.check_path(sparse_over_a6_limit(), 0.0)
    with pytest.raises(SafetyViolation, match="before now"):
        layer.check_path(typical_swing(SPEC), 5.0)


def test_a_segment_too_long_to_compute_is_rejected_not_waved_through():
    """Two samples 1e308 s apart moving at 6 rad/s on A1 (within its limit): the path's extremes
    overflow, and the layer rejects the trajectory rather than read NaN as within the limits."""
    q = np.tile(SPEC.q_ready, (2, 1))
    dq = np.zeros_like(q)
    dq[:, 0] = 6.0
    traj = JointTrajectory(0.0, SPEC.joint_names, np.array([0.0, 1e308]), q, dq, np.zeros_like(q))
    with pytest.raises(SafetyViolation, match="joint_a1 is .* between samples 0 and 1"):
        SafetyLayer(SPEC).check(traj)
