"""The robot registry: `load(name) -> RobotSpec` (a spec's Pinocchio model: `robots.kinematics`).

A `RobotSpec` names a URDF (the single source of kinematics and inertia for
both Pinocchio and MuJoCo) and carries what a URDF cannot hold: the
acceleration and jerk limits, the reflected rotor inertia (armature), the
ready pose and where the arm stands relative to the table (`base_pose`,
world_from_base, DESIGN.md frames: origin at the centre of the playing
surface, x toward the opponent, z up).

Limits of the KR 6 R900 sixx ("kr6"). Positions and speeds are the
datasheet's (see the URDF's header). KUKA publishes no acceleration, jerk or
torque limits, so they are chosen:

* acceleration `ddq_max = dq_max / 0.1 s`: each axis reaches full speed in
  0.1 s, which is what a 0.3 s table-tennis swing needs (accelerate, hit at
  speed, brake) and what a KR AGILUS does in practice (it reaches full speed
  in well under a tenth of a second in short moves);
* jerk `dddq_max = ddq_max / 0.04 s`: the acceleration ramps in 40 ms, a
  quarter of the lowest structural resonance period one expects of a small
  industrial arm (~6 Hz, 0.17 s), so the swing excites it little;
* torque `tau_max` (also the URDF's efforts and the MuJoCo motors' ranges):
  1.25 x the largest inverse-dynamics torque (Pinocchio RNEA: gravity,
  inertia, armature, damping) met over 200 random jerk-limited swings at
  these speed/acceleration/jerk limits within 0.8 rad of the ready pose
  (A1 375, A2 506, A3 179, A4 9.8, A5 9.8, A6 1.9 N m; `ttbot bench robot`
  prints it), so the acceleration limits are reachable wherever the arm plays;
  A1 has 520 N m (1.4 x) because on the rail the carriage's acceleration
  loads it too (471 N m needed there).
  They are peak (short-burst) output torques, as gear-box peaks go for a 6 kg
  payload arm; the wrist's are of the order of KUKA's permitted wrist
  moments for the rated payload.
* armature: rotor inertia reflected through the gears (J_motor * ratio^2),
  about 0.3 kg m^2 on the main axes, a few hundredths on the wrist.

The rail ("kr6_rail") adds a linear axis along world y, the arrangement
Google DeepMind's table-tennis robot uses to cover the table's width: +-0.6 m,
2 m/s, 10 m/s^2 (full speed in 0.2 s: the carriage carries the 52 kg arm),
jerk 250 m/s^3; its force limit, 1600 N, is 1.2 x the largest need over the
same random swings (1333 N).

"kr6_near" is the same arm on a pedestal 0.2 m closer to the table, 0.53 m behind the near end line,
so that the racket meets short serves (those that would bounce twice on the robot's half) over the
table: from its ready pose the IK puts the racket centre 0.12-0.2 m above the surface at x = -1.05 m
(0.32 m in from the end line) across y = -0.5..0.5 m; the kr6, from its own, reaches none of them
(tests/test_robots_spec.py). Closer still (0.43-0.48 m behind the line) the arm returned fewer serves
in the closed loop: it met the ball earlier, and fast deep serves too near its base. The README
("Robots") gives the measured figures against kr6.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robots.descriptions import DESCRIPTIONS_DIR
from robots.kinematics import urdf_limits
from ttbot.arrays import checked_frozen_array
from ttbot.errors import RobotError

FloatArray = NDArray[np.float64]

RACKET_FRAME = "racket_center"


def _ro(a: ArrayLike, shape: tuple[int, ...], name: str) -> FloatArray:
    def error(arr: FloatArray) -> RobotError:
        return RobotError(f"RobotSpec.{name}: expected a finite array of shape {shape}, got {arr.shape}")

    return checked_frozen_array(a, shape, error)


@dataclass(frozen=True, kw_only=True, eq=False)
class RobotSpec:
    """Everything the planner, drivers and simulator need to know about one arm.

    Attributes:
        name: registry name ("kr6", "kr6_rail", ...).
        urdf_path: the URDF, single source of kinematics and inertia.
        joint_names: the actuated joints, in the order of every joint vector.
        q_min, q_max: position limits [rad] ([m] for a prismatic joint).
        dq_max: speed limits [rad/s] ([m/s]).
        ddq_max: acceleration limits [rad/s^2] ([m/s^2]).
        dddq_max: jerk limits [rad/s^3] ([m/s^3]).
        tau_max: torque limits [N m] ([N]).
        armature: reflected rotor inertia added to each joint [kg m^2] ([kg]).
        damping: viscous joint friction [N m s/rad] (from the URDF's dynamics).
        q_ready: the ready pose [rad] ([m]).
        racket_frame: the frame at the blade centre, z axis = blade normal.
        base_pose: world_from_base, a 4x4 homogeneous transform [m].
    """

    name: str
    urdf_path: Path
    joint_names: tuple[str, ...]
    q_min: FloatArray
    q_max: FloatArray
    dq_max: FloatArray
    ddq_max: FloatArray
    dddq_max: FloatArray
    tau_max: FloatArray
    armature: FloatArray
    damping: FloatArray
    q_ready: FloatArray
    racket_frame: str = RACKET_FRAME
    base_pose: FloatArray

    def __post_init__(self) -> None:
        n = len(self.joint_names)
        object.__setattr__(self, "joint_names", tuple(self.joint_names))
        object.__setattr__(self, "urdf_path", Path(self.urdf_path))
        for f in (
            "q_min",
            "q_max",
            "dq_max",
            "ddq_max",
            "dddq_max",
            "tau_max",
            "armature",
            "damping",
            "q_ready",
        ):
            object.__setattr__(self, f, _ro(getattr(self, f), (n,), f))
        object.__setattr__(self, "base_pose", _ro(self.base_pose, (4, 4), "base_pose"))
        if not np.all(self.q_min < self.q_max):
            raise RobotError(f"RobotSpec {self.name}: q_min must be below q_max")
        for f in ("dq_max", "ddq_max", "dddq_max", "tau_max"):
            if not np.all(getattr(self, f) > 0):
                raise RobotError(f"RobotSpec {self.name}: {f} must be > 0")
        if np.any(self.q_ready < self.q_min) or np.any(self.q_ready > self.q_max):
            raise RobotError(f"RobotSpec {self.name}: q_ready lies outside the position limits")
        rot = self.base_pose[:3, :3]
        if not np.allclose(rot @ rot.T, np.eye(3), atol=1e-9) or not np.allclose(
            self.base_pose[3], [0, 0, 0, 1]
        ):
            raise RobotError(f"RobotSpec {self.name}: base_pose must be a rigid transform")

    @property
    def nq(self) -> int:
        """Number of actuated joints."""
        return len(self.joint_names)


def pose(xyz: tuple[float, float, float], yaw: float = 0.0) -> FloatArray:
    """A 4x4 world_from_base transform: translation `xyz` [m], rotation `yaw` [rad] about z."""
    c, s = math.cos(yaw), math.sin(yaw)
    t = np.eye(4)
    t[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    t[:3, 3] = xyz
    return t


# The KR 6 stands on a pedestal 0.9 m behind the near end line (x = -1.37 m), facing +x, its mounting
# flange 0.16 m below the table surface, so the shoulder (A2) is 0.24 m above it: the centre of the
# hitting region (x in [-1.9, -1.3], y in [-0.8, 0.8], z in [0, 0.6]) lies within the arm's reach.
KR6_BASE = (-2.10, 0.0, -0.16)
# Ready pose [rad]: racket centre at about (-1.55, 0, 0.30) m, blade normal toward the incoming ball
# (+x, tilted 14 deg up), handle down, every joint well inside its range (tests/test_robots_spec.py).
KR6_READY = (0.0, -1.44, 1.83, 0.0, 0.94, math.pi)
# "kr6_near": the same mounting height, 0.2 m closer to the table (module docstring); its ready pose puts
# the racket centre at about (-1.45, 0, 0.30) m, 0.45 m in front of the A1 axis (the kr6's is 0.55 m
# in front of it), blade normal +x tilted 14 deg up, handle down.
KR6_NEAR_BASE = (-1.90, 0.0, -0.16)
KR6_NEAR_READY = (0.0, -1.66, 2.06, 0.0, 0.93, math.pi)
KR6_TIME_TO_FULL_SPEED = 0.1  # [s]
KR6_JERK_RAMP = 0.04  # [s]
KR6_ARMATURE = (0.3, 0.3, 0.2, 0.03, 0.03, 0.01)  # [kg m^2]
RAIL_LIMITS = {"ddq": 10.0, "armature": 2.0}  # [m/s^2], [kg] (motor and belt reflected)


def _kr6(name: str, rail: bool, base: tuple[float, float, float], ready: tuple[float, ...]) -> RobotSpec:
    """The KR 6 `name`, on the y rail or not, its mounting flange at `base` [m] (world frame, facing
    +x), in the ready pose `ready` of its six axes [rad] (the rail's ready position is its middle)."""
    arm = tuple(f"joint_a{i}" for i in range(1, 7))
    joints = (("joint_rail",) if rail else ()) + arm
    path = DESCRIPTIONS_DIR / ("kr6r900_rail.urdf" if rail else "kr6r900.urdf")
    lim = urdf_limits(path, joints)
    ddq = lim["dq_max"] / KR6_TIME_TO_FULL_SPEED
    if rail:
        ddq[0] = RAIL_LIMITS["ddq"]
    armature = np.array(((RAIL_LIMITS["armature"],) if rail else ()) + KR6_ARMATURE)
    q_ready = np.array(((0.0,) if rail else ()) + ready)
    # The rail's own base sits 0.1 m lower, so the arm's mounting flange is where the fixed arm's is.
    base_pose = pose((base[0], base[1], base[2] - 0.10)) if rail else pose(base)
    return RobotSpec(
        name=name,
        urdf_path=path,
        joint_names=joints,
        ddq_max=ddq,
        dddq_max=ddq / KR6_JERK_RAMP,
        armature=armature,
        q_ready=q_ready,
        base_pose=base_pose,
        **lim,
    )


def _panda() -> RobotSpec:
    try:
        import example_robot_data  # type: ignore[import-not-found]
    except ImportError as exc:
        raise RobotError(
            "robot 'panda' needs the optional package example-robot-data: pip install example-robot-data"
        ) from exc
    from robots.descriptions.generate import urdf_with_racket

    rel = "panda_description/urdf/panda.urdf"
    src = Path(example_robot_data.getModelPath(rel)) / rel
    path = urdf_with_racket(src, parent_link="panda_link8", name="panda_racket")
    joints = tuple(f"panda_joint{i}" for i in range(1, 8))
    lim = urdf_limits(path, joints)
    # Franka's published limits (Franka Control Interface documentation).
    ddq = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])
    dddq = np.array([7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0])
    return RobotSpec(
        name="panda",
        urdf_path=path,
        joint_names=joints,
        ddq_max=ddq,
        dddq_max=dddq,
        armature=np.full(7, 0.1),
        q_ready=np.array([0.0, -0.3, 0.0, -2.0, 0.0, 1.9, 0.785]),
        base_pose=pose((-1.75, 0.0, 0.0)),
        **lim,
    )


REGISTRY: dict[str, Callable[[], RobotSpec]] = {
    "kr6": lambda: _kr6("kr6", rail=False, base=KR6_BASE, ready=KR6_READY),
    "kr6_rail": lambda: _kr6("kr6_rail", rail=True, base=KR6_BASE, ready=KR6_READY),
    "kr6_near": lambda: _kr6("kr6_near", rail=False, base=KR6_NEAR_BASE, ready=KR6_NEAR_READY),
    "panda": _panda,
}
DEFAULT_ROBOT = "kr6"


def names() -> tuple[str, ...]:
    """The registered robot names."""
    return tuple(REGISTRY)


def load(name: str = DEFAULT_ROBOT) -> RobotSpec:
    """The spec of robot `name`; unknown names raise `RobotError` listing the known ones."""
    if name not in REGISTRY:
        raise RobotError(f"unknown robot {name!r}; known robots: {', '.join(REGISTRY)}")
    return REGISTRY[name]()
