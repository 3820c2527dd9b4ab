"""The arm's kinematics on Pinocchio: its model in the world frame, forward kinematics of one or many
configurations, frame Jacobians, and the spheres that stand for the arm in every collision rule.

This is where Pinocchio builds an arm: `pinocchio_model(spec)` loads the spec's URDF, applies its
base pose to the joints and frames hanging from the universe (so that every placement Pinocchio
computes is in the world frame) and its armature; `urdf_limits` reads a URDF's limits for the
registry (`robots.spec`). `ArmKinematics(spec)` holds such a model and its data:

* `racket_pose(q)` and `racket_poses(qs)`: the racket frame's position [m] and rotation (columns:
  the blade axes, then the normal) at one configuration, or at each row of `qs`;
* `sphere_centres(qs)`: the centres (len(qs), N, 3) [m] of the N `spheres` at each row of `qs`;
* `update(q)`, then `position(frame)`, `placement(frame)` and `jacobian(frame)`: frame placements
  and frame Jacobians (`LOCAL_WORLD_ALIGNED`: linear rows J_v, then angular rows J_w) at one
  configuration, for the IK.

Many configurations are evaluated as Pinocchio is meant to be called: one `forwardKinematics` per
configuration, then `updateFramePlacement` of only the frames asked for (about 4 us a configuration
for the six frames of the KR 6's spheres, from Python, most of it the copies out of Pinocchio).

The spheres (`ArmSpheres`), in this order: one on the origin of each frame of `ARM_SPHERES` present
in the model (the joints from the shoulder outward, radius the link's half-width), one halfway
along the upper arm and one along the forearm (between the first two and the next two of those,
radius the smaller one's), and `RIM_OFFSETS`: points of the blade in the racket frame (its rim and
its centre, `RIM_RADIUS` each). The safety layer (`robots.safety`) keeps all of them out of its
keep-out boxes; the IK (`planning.ik`) keeps the frame and blade spheres above the boxes under them.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ttbot.errors import RobotError

if TYPE_CHECKING:
    import pinocchio as pin

    from robots.spec import RobotSpec

FloatArray = NDArray[np.float64]

# (frame name, radius [m]) of the spheres on the arm's joint origins; points of the blade (x, y) [m]
# in the racket frame, and their radius [m]
ARM_SPHERES = (("link_2", 0.08), ("link_3", 0.08), ("link_4", 0.06), ("link_5", 0.06), ("link_6", 0.04))
MID_PAIRS = ((0, 1), (2, 3))  # spheres halfway between these frame spheres: upper arm, forearm
RIM_OFFSETS = ((0.075, 0.0), (-0.075, 0.0), (0.0, 0.075), (0.0, -0.075), (0.0, 0.0))
RIM_RADIUS = 0.01


def urdf_limits(path: Path, joints: tuple[str, ...]) -> dict[str, Any]:
    """Position, speed, effort limits and damping of `joints`, read from the URDF at `path`."""
    import pinocchio as pin

    model = pin.buildModelFromUrdf(str(path))
    missing = [j for j in joints if not model.existJointName(j)]
    if missing:
        raise RobotError(f"{path}: joints {missing} not found")
    idx = [model.joints[model.getJointId(j)].idx_q for j in joints]
    vdx = [model.joints[model.getJointId(j)].idx_v for j in joints]
    return {
        "q_min": model.lowerPositionLimit[idx].copy(),
        "q_max": model.upperPositionLimit[idx].copy(),
        "dq_max": model.velocityLimit[vdx].copy(),
        "tau_max": model.effortLimit[vdx].copy(),
        "damping": model.damping[vdx].copy(),
    }


def pinocchio_model(spec: RobotSpec) -> tuple[pin.Model, pin.Data, int]:
    """Pinocchio model of `spec` with its base pose applied, so that kinematics are in the world frame.

    Joints other than `spec.joint_names` are not expected (the URDFs hold only actuated and fixed
    joints); the configuration vector is ordered like `spec.joint_names`.

    Returns:
        (model, data, racket_frame_id).
    """
    import pinocchio as pin

    model = pin.buildModelFromUrdf(str(spec.urdf_path))
    names_in_model = tuple(model.names[1:])
    if names_in_model != spec.joint_names:
        raise RobotError(
            f"{spec.urdf_path}: joints {names_in_model} do not match the spec's {spec.joint_names}"
        )
    world_from_base = pin.SE3(spec.base_pose[:3, :3].copy(), spec.base_pose[:3, 3].copy())
    for j in range(1, model.njoints):
        if model.parents[j] == 0:
            model.jointPlacements[j] = world_from_base * model.jointPlacements[j]
    for f in model.frames:
        if f.parentJoint == 0 and f.name != "universe":
            f.placement = world_from_base * f.placement
    model.armature[:] = spec.armature
    if not model.existFrame(spec.racket_frame):
        raise RobotError(f"{spec.urdf_path}: no frame {spec.racket_frame!r}")
    return model, model.createData(), model.getFrameId(spec.racket_frame)


@dataclass(frozen=True)
class ArmSpheres:
    """The spheres standing for an arm (see the module docstring), in the order of their centres.

    Attributes:
        labels: each sphere's name: its frame's, "a-b" for a sphere between frames a and b,
            "racket" for the blade's.
        radii: (N,) [m], read-only.
        frames: Pinocchio frame ids of the first len(frames) spheres.
        mid_pairs: for each of the next len(mid_pairs) spheres, the two frame spheres it lies between.
        rim: (R, 2) the last R spheres' offsets along the racket frame's x and y axes [m], read-only.
    """

    labels: tuple[str, ...]
    radii: FloatArray
    frames: tuple[int, ...]
    mid_pairs: tuple[tuple[int, int], ...]
    rim: FloatArray

    @property
    def on_frames_and_blade(self) -> NDArray[np.intp]:
        """Indices of the frame spheres, then the blade's (those the IK keeps above the boxes)."""
        n, m = len(self.frames), len(self.mid_pairs)
        return np.r_[np.arange(n), np.arange(n + m, len(self.labels))]


def arm_spheres(model: Any) -> ArmSpheres:
    """The spheres of `ARM_SPHERES`, `MID_PAIRS` and `RIM_OFFSETS` on the Pinocchio `model`."""
    present = {f.name for f in model.frames}
    on = [(n, r) for n, r in ARM_SPHERES if n in present]
    pairs = tuple((a, b) for a, b in MID_PAIRS if b < len(on))
    labels = [n for n, _ in on] + [f"{on[a][0]}-{on[b][0]}" for a, b in pairs] + ["racket"] * len(RIM_OFFSETS)
    radii = [r for _, r in on] + [min(on[a][1], on[b][1]) for a, b in pairs] + [RIM_RADIUS] * len(RIM_OFFSETS)
    radii_a = np.array(radii, dtype=np.float64)
    rim = np.array(RIM_OFFSETS, dtype=np.float64).reshape(-1, 2)
    for a in (radii_a, rim):
        a.setflags(write=False)
    frames = tuple(int(model.getFrameId(n)) for n, _ in on)
    return ArmSpheres(labels=tuple(labels), radii=radii_a, frames=frames, mid_pairs=pairs, rim=rim)


class ArmKinematics:
    """Forward kinematics, frame Jacobians and the collision spheres of one arm (module docstring).

    Attributes:
        spec: the arm. model, data: its Pinocchio model (world frame) and the data every call uses.
        racket: the racket frame's id. spheres: the spheres standing for the arm.
    """

    def __init__(self, spec: RobotSpec) -> None:
        import pinocchio as pin

        self._pin = pin
        self.spec = spec
        self.model, self.data, self.racket = pinocchio_model(spec)
        self.spheres = arm_spheres(self.model)
        self._world = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

    def racket_pose(self, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Racket-centre position [m] and rotation (columns: blade axes, normal) at `q` [rad]."""
        self._pin.forwardKinematics(self.model, self.data, q)
        m = self._pin.updateFramePlacement(self.model, self.data, self.racket)
        return m.translation.copy(), m.rotation.copy()

    def racket_poses(self, qs: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Racket-centre positions (T, 3) [m] and rotations (T, 3, 3) at each row of `qs` (T, nq)."""
        pin, model, data, fid = self._pin, self.model, self.data, self.racket
        qs = np.atleast_2d(np.asarray(qs, dtype=np.float64))
        pos, rot = np.empty((len(qs), 3)), np.empty((len(qs), 3, 3))
        for k, q in enumerate(qs):
            pin.forwardKinematics(model, data, q)
            m = pin.updateFramePlacement(model, data, fid)
            pos[k], rot[k] = m.translation, m.rotation
        return pos, rot

    def sphere_centres(self, qs: FloatArray) -> FloatArray:
        """Centres (T, N, 3) [m] of the N spheres at each row of `qs` (T, nq) [rad]."""
        pin, model, data, sp = self._pin, self.model, self.data, self.spheres
        qs = np.atleast_2d(np.asarray(qs, dtype=np.float64))
        frames = (*sp.frames, self.racket)
        placements = []  # per configuration, the 4 x 4 placement of each sphere frame, then the racket's
        for q in qs:
            pin.forwardKinematics(model, data, q)
            placements += [pin.updateFramePlacement(model, data, f).homogeneous for f in frames]
        m = np.array(placements).reshape(len(qs), len(frames), 4, 4)
        links, pc, rc = m[:, :-1, :3, 3], m[:, -1, :3, 3], m[:, -1, :3, :3]
        mids = [0.5 * (links[:, a : a + 1] + links[:, b : b + 1]) for a, b in sp.mid_pairs]
        # the blade's points: offsets along the racket frame's x and y axes (the rotation's columns)
        rim = pc[:, None, :] + (sp.rim[:, :1] * rc[:, None, :, 0] + sp.rim[:, 1:] * rc[:, None, :, 1])
        return np.concatenate([links, *mids, rim], axis=1)

    def update(self, q: FloatArray) -> None:
        """Compute every frame placement and the joint Jacobians at `q` [rad], for `placement` and
        `jacobian` (Pinocchio's `computeJointJacobians`, then `updateFramePlacements`)."""
        self._pin.computeJointJacobians(self.model, self.data, q)
        self._pin.updateFramePlacements(self.model, self.data)

    def position(self, frame: int) -> FloatArray:
        """Position [m] of frame `frame` at the configuration of the last `update`."""
        p: FloatArray = self.data.oMf[frame].translation.copy()
        return p

    def placement(self, frame: int) -> tuple[FloatArray, FloatArray]:
        """Position [m] and rotation of frame `frame` at the configuration of the last `update`."""
        m = self.data.oMf[frame]
        return m.translation.copy(), m.rotation.copy()

    def jacobian(self, frame: int) -> FloatArray:
        """The 6 x nq Jacobian of frame `frame` (linear rows, then angular, world-aligned) at the
        configuration of the last `update`."""
        jac: FloatArray = self._pin.getFrameJacobian(self.model, self.data, frame, self._world)
        return jac
