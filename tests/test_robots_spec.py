"""Tests of robots.spec: the registry, the limits read from the URDF, the world-frame Pinocchio model."""

import math

import numpy as np
import pinocchio as pin
import pytest

import robots
from robots.spec import RobotSpec
from ttbot.errors import RobotError

DEG = math.pi / 180


def test_kr6_limits_are_the_datasheet_values():
    """Position ranges and speeds of the kr6 equal the KR 6 R900 sixx datasheet's, in radians."""
    s = robots.load("kr6")
    assert s.joint_names == tuple(f"joint_a{i}" for i in range(1, 7))
    np.testing.assert_allclose(np.degrees(s.q_min), [-170, -190, -120, -185, -120, -350])
    np.testing.assert_allclose(np.degrees(s.q_max), [170, 45, 156, 185, 120, 350])
    np.testing.assert_allclose(np.degrees(s.dq_max), [360, 300, 360, 381, 388, 615])
    np.testing.assert_allclose(s.ddq_max, s.dq_max / 0.1)
    np.testing.assert_allclose(s.dddq_max, s.ddq_max / 0.04)


def test_kr6_reach_and_mass_match_the_datasheet():
    """The wrist point is 901.5 mm from the A1 axis when the arm is stretched; the arm weighs 52 kg."""
    s = robots.load("kr6")
    model, data, _ = robots.pinocchio_model(s)
    q = np.array([0.0, 0.0, math.atan2(35, 420), 0, 0, 0])  # forearm tilted so the wrist lies on the A2 line
    pin.forwardKinematics(model, data, q)
    wrist = data.oMi[model.getJointId("joint_a5")].translation
    a1 = data.oMi[model.getJointId("joint_a1")].translation
    assert math.hypot(*(wrist - a1)[:2]) == pytest.approx(0.9015, abs=5e-4)
    masses = {model.names[i]: model.inertias[i].mass for i in range(1, model.njoints)}
    base = pin.buildModelFromUrdf(str(s.urdf_path))  # the base link is fixed: its mass sits in the universe
    arm_mass = sum(masses.values()) + base.inertias[0].mass - 0.4  # less the racket and its adapter
    assert arm_mass == pytest.approx(52.0, abs=0.01)


def test_ready_pose_faces_the_ball_inside_the_hitting_region():
    """In the ready pose the blade centre is behind the end line, over the table height, and its normal
    faces the incoming ball (+x); every joint is at least 0.3 rad from its limits."""
    for name in ("kr6", "kr6_rail", "kr6_near"):
        s = robots.load(name)
        model, data, fid = robots.pinocchio_model(s)
        pin.framesForwardKinematics(model, data, s.q_ready)
        m = data.oMf[fid]
        assert -1.9 <= m.translation[0] <= -1.37 and abs(m.translation[1]) < 0.1
        assert 0.15 <= m.translation[2] <= 0.45
        assert m.rotation[:, 2] @ [1, 0, 0] > 0.9
        margin = np.minimum(s.q_ready - s.q_min, s.q_max - s.q_ready)
        assert np.all(margin[-6:] >= 0.3)


def test_base_pose_places_the_arm_behind_the_end_line():
    """The base stands behind the near end line (x < -1.37 m) and is a rigid transform."""
    for name in ("kr6", "kr6_rail", "kr6_near"):
        s = robots.load(name)
        assert s.base_pose[0, 3] < -1.37 - 0.3
        np.testing.assert_allclose(s.base_pose[:3, :3] @ s.base_pose[:3, :3].T, np.eye(3), atol=1e-12)


def test_world_model_is_base_pose_times_urdf_model():
    """Pinocchio FK of the world model equals base_pose times the FK of the bare URDF model."""
    s = robots.load("kr6_rail")
    model, data, fid = robots.pinocchio_model(s)
    bare = pin.buildModelFromUrdf(str(s.urdf_path))
    bdata = bare.createData()
    rng = np.random.default_rng(1)
    for _ in range(5):
        q = rng.uniform(s.q_min, s.q_max)
        pin.framesForwardKinematics(model, data, q)
        pin.framesForwardKinematics(bare, bdata, q)
        np.testing.assert_allclose(
            data.oMf[fid].homogeneous, s.base_pose @ bdata.oMf[fid].homogeneous, atol=1e-12
        )


def test_rail_is_a_prismatic_axis_along_world_y():
    """Moving the rail joint by d moves the racket by d along world y and changes nothing else."""
    s = robots.load("kr6_rail")
    assert s.joint_names[0] == "joint_rail"
    model, data, fid = robots.pinocchio_model(s)
    pin.framesForwardKinematics(model, data, s.q_ready)
    p0 = data.oMf[fid].translation.copy()
    q = s.q_ready.copy()
    q[0] = 0.4
    pin.framesForwardKinematics(model, data, q)
    np.testing.assert_allclose(data.oMf[fid].translation - p0, [0, 0.4, 0], atol=1e-12)


def test_near_arm_is_the_kr6_on_a_closer_pedestal():
    """kr6_near is the kr6's URDF and limits, its base 0.2 m closer to the table at the same height."""
    near, kr6 = robots.load("kr6_near"), robots.load("kr6")
    assert near.urdf_path == kr6.urdf_path and near.joint_names == kr6.joint_names
    for f in ("q_min", "q_max", "dq_max", "ddq_max", "dddq_max", "tau_max", "armature", "damping"):
        np.testing.assert_array_equal(getattr(near, f), getattr(kr6, f))
    np.testing.assert_allclose(near.base_pose[:3, 3] - kr6.base_pose[:3, 3], [0.2, 0, 0], atol=1e-12)


def test_near_arm_reaches_over_the_table_where_the_kr6_does_not():
    """The racket centre of kr6_near reaches over the table 0.32 m in from the end line (x = -1.05 m),
    across y = -0.5..0.5 m and 0.12-0.2 m above the surface (where short serves are met), the blade
    facing the opponent 12 deg up, in poses the table's safety layer accepts (every link and the
    blade above the table); from its ready pose the IK brings the kr6 to none of them."""
    from planning.ik import RacketIK
    from planning.keep_out import table_safety
    from robots.safety import SafetyLayer

    normal = np.array([math.cos(12 * DEG), 0.0, math.sin(12 * DEG)])
    points = [np.array([-1.05, y, z]) for y in (-0.5, 0.0, 0.5) for z in (0.12, 0.2)]
    for name, expected in (("kr6_near", True), ("kr6", False)):
        s = robots.load(name)
        ik, safety = RacketIK(s), SafetyLayer(s, table_safety())
        for p in points:
            sol = ik.solve_pose(p, normal, s.q_ready)
            assert sol.reached == expected, (name, p)
            if sol.reached:
                safety.check_pose(sol.q)  # raises SafetyViolation if any sphere enters a keep-out box


def test_unknown_name_lists_the_known_ones():
    """An unknown robot name raises RobotError naming every registered robot."""
    with pytest.raises(RobotError, match="kr6, kr6_rail, kr6_near, panda"):
        robots.load("kr7")


def test_panda_without_its_package_names_the_pip_command():
    """'panda' without example-robot-data installed raises RobotError with the pip command."""
    try:
        import example_robot_data  # noqa: F401
    except ImportError:
        with pytest.raises(RobotError, match="pip install example-robot-data"):
            robots.load("panda")
    else:
        assert robots.load("panda").nq == 7


def test_spec_arrays_are_read_only_and_validated():
    """Spec arrays cannot be written; a spec whose ready pose breaks its limits is rejected."""
    s = robots.load("kr6")
    with pytest.raises(ValueError):
        s.q_min[0] = 0.0
    kwargs = {f: getattr(s, f) for f in RobotSpec.__dataclass_fields__}
    kwargs["q_ready"] = s.q_max + 0.1
    with pytest.raises(RobotError, match="q_ready"):
        RobotSpec(**kwargs)
