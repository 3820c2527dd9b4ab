"""Tests of robots.kinematics: the world-frame Pinocchio model, the batch forward kinematics, the
frame Jacobians and the spheres standing for the arm."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import robots
from robots.kinematics import ARM_SPHERES, RIM_OFFSETS, RIM_RADIUS, ArmKinematics, arm_spheres

SPECS = ("kr6", "kr6_rail")


@pytest.fixture(scope="module", params=SPECS)
def kin(request: pytest.FixtureRequest) -> ArmKinematics:
    return ArmKinematics(robots.load(request.param))


def _configurations(kin: ArmKinematics, n: int, seed: int = 0) -> np.ndarray:
    s = kin.spec
    return np.random.default_rng(seed).uniform(s.q_min, s.q_max, (n, s.nq))


def test_racket_poses_equal_pinocchio_frame_placements(kin: ArmKinematics) -> None:
    """The batched racket poses are exactly Pinocchio's `framesForwardKinematics` placements of the
    racket frame, at random configurations, and `racket_pose` gives the same one by one."""
    model, data, fid = robots.pinocchio_model(kin.spec)
    qs = _configurations(kin, 50)
    pos, rot = kin.racket_poses(qs)
    for q, p, r in zip(qs, pos, rot, strict=True):
        pin.framesForwardKinematics(model, data, q)
        assert np.array_equal(p, data.oMf[fid].translation)
        assert np.array_equal(r, data.oMf[fid].rotation)
        p1, r1 = kin.racket_pose(q)
        assert np.array_equal(p1, p) and np.array_equal(r1, r)


def test_sphere_centres_follow_the_frames_and_the_blade(kin: ArmKinematics) -> None:
    """Each sphere sits on its frame's origin, halfway between its two frames, or at its offset in
    the racket frame's blade plane (Pinocchio's placements, at random configurations)."""
    model, data, fid = robots.pinocchio_model(kin.spec)
    sp = kin.spheres
    qs = _configurations(kin, 20, seed=1)
    centres = kin.sphere_centres(qs)
    assert centres.shape == (len(qs), len(sp.labels), 3)
    nf, nm = len(sp.frames), len(sp.mid_pairs)
    for q, c in zip(qs, centres, strict=True):
        pin.framesForwardKinematics(model, data, q)
        frames = np.array([data.oMf[f].translation for f in sp.frames])
        np.testing.assert_allclose(c[:nf], frames, atol=1e-12)
        for k, (a, b) in enumerate(sp.mid_pairs):
            np.testing.assert_allclose(c[nf + k], 0.5 * (frames[a] + frames[b]), atol=1e-12)
        m = data.oMf[fid]
        blade = m.translation + np.array(RIM_OFFSETS) @ m.rotation[:, :2].T
        np.testing.assert_allclose(c[nf + nm :], blade, atol=1e-12)


def test_spheres_of_the_kr6_are_the_listed_ones() -> None:
    """The KR 6 has every listed frame: five frame spheres, the upper-arm and forearm spheres (the
    smaller radius of their ends) and five blade spheres, with read-only radii."""
    sp = ArmKinematics(robots.load("kr6")).spheres
    names = [n for n, _ in ARM_SPHERES]
    assert sp.labels == (*names, "link_2-link_3", "link_4-link_5", *["racket"] * len(RIM_OFFSETS))
    np.testing.assert_array_equal(sp.radii, [0.08, 0.08, 0.06, 0.06, 0.04, 0.08, 0.06] + [RIM_RADIUS] * 5)
    assert sp.on_frames_and_blade.tolist() == [0, 1, 2, 3, 4, 7, 8, 9, 10, 11]
    with pytest.raises(ValueError):
        sp.radii[0] = 1.0


def test_a_model_without_the_listed_frames_keeps_only_the_blade() -> None:
    """An arm whose frames carry other names (a bare two-link model) is represented by the blade's
    spheres alone, with no sphere between frames."""
    model = pin.Model()
    j = model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "j1")
    model.addFrame(pin.Frame("tip", j, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    sp = arm_spheres(model)
    assert sp.frames == () and sp.mid_pairs == () and sp.labels == ("racket",) * len(RIM_OFFSETS)


def test_frame_jacobians_match_finite_differences(kin: ArmKinematics) -> None:
    """The racket's linear Jacobian rows, and a link's, predict the frames' motion for a small joint
    step (central differences of the forward kinematics)."""
    rng = np.random.default_rng(2)
    link = kin.spheres.frames[-1]
    for q in _configurations(kin, 5, seed=3):
        kin.update(q)
        jac, jac_link = kin.jacobian(kin.racket), kin.jacobian(link)
        p, rot = kin.placement(kin.racket)
        assert np.array_equal(kin.position(kin.racket), p) and rot.shape == (3, 3)
        dq, h = rng.normal(size=q.size), 1e-6
        plus, minus = kin.racket_poses(np.array([q + h * dq, q - h * dq]))[0]
        np.testing.assert_allclose((plus - minus) / (2 * h), jac[:3] @ dq, atol=1e-6)
        c = kin.sphere_centres(np.array([q + h * dq, q - h * dq]))[:, len(kin.spheres.frames) - 1]
        np.testing.assert_allclose((c[0] - c[1]) / (2 * h), jac_link[:3] @ dq, atol=1e-6)


def test_the_model_is_in_the_world_frame(kin: ArmKinematics) -> None:
    """The racket's world pose is the base pose times its pose in the bare URDF model."""
    bare = pin.buildModelFromUrdf(str(kin.spec.urdf_path))
    data = bare.createData()
    fid = bare.getFrameId(kin.spec.racket_frame)
    for q in _configurations(kin, 5, seed=4):
        pin.framesForwardKinematics(bare, data, q)
        p, rot = kin.racket_pose(q)
        world = kin.spec.base_pose @ data.oMf[fid].homogeneous
        np.testing.assert_allclose(p, world[:3, 3], atol=1e-12)
        np.testing.assert_allclose(rot, world[:3, :3], atol=1e-12)
