"""ttbot messages as Foxglove's well-known schemas, for the app's 3D, image and log panels.

`SceneWriter.write(message, log_time)` turns one decoded message into what
the app draws, every entity in the world frame (`world`):

* `BallObservation`: the observed ball (blue) on `/scene/ball`; the true one
  (orange) comes from the simulator's truth (`truth`);
* `BallPrediction`: the predicted path (a line through its samples), its
  uncertainty as 2-sigma ellipsoids at eight samples, and the predicted
  bounce, on `/scene/prediction`. The position covariance at a sample time
  t is the estimate's propagated by free flight, linearised (pos(t) = pos +
  (t - t_est) vel): P(t) = P_pp + dt (P_pv + P_vp) + dt^2 P_vv, the same
  model as the hit-point scoring's sigma (`planning.hit_point`), with its
  directions;
* `PlanSummary`: the planned hit point and racket velocity (an arrow of the
  distance covered in 0.1 s) on `/scene/plan`; `TrialInfo`: the landing
  target there, the last trial's plan cleared; `JointTrajectory`: the
  racket's path along the swing;
* `JointState`: the arm's link frames on `/tf` (each URDF link in its parent
  link, by the arm's Pinocchio kinematics) and the racket's blade on
  `/scene/racket`;
* `FrameSet` with images (drawn or rendered cameras): every `image_every`-th
  frame of a trial as a JPEG `CompressedImage` per camera on `/camera/<name>`;
* `Heartbeat`, `TrialInfo`, `TrialEvent`, `ArmCommand`: a `Log` line on `/log`.

Every timestamp is the message's receive time, the file's log time, so that
the app's clock, the transforms and the scene agree (sim time stays in the
raw channels and in the ground truth).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from foxglove import channels
from foxglove import messages as fg
from scipy.spatial.transform import Rotation

import ttbot.recording.format as fmt
from perception.observation import BallObservation
from prediction.types import BallPrediction, BallState
from robots.kinematics import ArmKinematics
from robots.spec import RobotSpec
from robots.trajectory import JointState, JointTrajectory
from sim.referee import TrialEvent
from ttbot.messages import ArmCommand, FrameSet, Heartbeat, PlanSummary, TrialInfo

BALL_DIAMETER_M = 0.04
BLADE_DIAMETER_M = 0.15
BLADE_THICKNESS_M = 0.01
ARROW_S = 0.1  # the racket-velocity arrow is the distance covered in this time [s]
ELLIPSOIDS = 8  # uncertainty ellipsoids along a predicted path
SIGMAS = 2.0  # their half-axes, in standard deviations
IDENTITY = (0.0, 0.0, 0.0, 1.0)  # quaternion (x, y, z, w)
COLORS = {
    "truth": (1.0, 0.55, 0.0, 1.0),
    "observed": (0.2, 0.5, 1.0, 0.9),
    "path": (0.1, 0.8, 0.3, 1.0),
    "sigma": (0.1, 0.8, 0.3, 0.15),
    "bounce": (0.1, 0.8, 0.3, 0.8),
    "hit": (1.0, 0.9, 0.0, 1.0),
    "swing": (0.9, 0.2, 0.9, 1.0),
    "racket": (0.85, 0.1, 0.1, 1.0),
    "target": (0.0, 0.9, 0.9, 0.6),
}


def position_covariances(prediction: BallPrediction, times: np.ndarray) -> np.ndarray:
    """(len(times), 3, 3) position covariances [m^2] along a prediction (module docstring)."""
    p = prediction.cov
    pp, pv, vv = p[0:3, 0:3], p[0:3, 3:6], p[3:6, 3:6]
    dt = (np.asarray(times) - prediction.t)[:, None, None]
    return pp + dt * (pv + pv.T) + dt**2 * vv


def ellipsoid(cov: np.ndarray, sigmas: float = SIGMAS) -> tuple[np.ndarray, np.ndarray]:
    """Full axis lengths [m] and rotation (columns: the axes) of the `sigmas` ellipsoid of `cov`."""
    values, vectors = np.linalg.eigh(0.5 * (cov + cov.T))
    if np.linalg.det(vectors) < 0:
        vectors[:, 0] = -vectors[:, 0]
    return 2.0 * sigmas * np.sqrt(np.maximum(values, 0.0)), vectors


def quaternion(rotation: np.ndarray) -> tuple[float, float, float, float]:
    """The unit quaternion (x, y, z, w) of a rotation matrix."""
    x, y, z, w = Rotation.from_matrix(rotation).as_quat()
    return (float(x), float(y), float(z), float(w))


class ArmFrames:
    """The arm's URDF links and the parent link of each, and their transforms at a joint state."""

    def __init__(self, spec: RobotSpec) -> None:
        import pinocchio as pin

        self.spec = spec
        self.kin = ArmKinematics(spec)
        frames = self.kin.model.frames
        self.links: list[tuple[int, str, str]] = []  # (frame id, link, parent link or the world)
        for fid, f in enumerate(frames):
            if f.type != pin.FrameType.BODY:
                continue
            parent = f.parentFrame
            while parent != 0 and frames[parent].type != pin.FrameType.BODY:
                parent = frames[parent].parentFrame
            self.links.append((fid, f.name, frames[parent].name if parent else fmt.WORLD_FRAME))
        self._ids = {name: fid for fid, name, _ in self.links}

    def q(self, state: JointState) -> np.ndarray | None:
        """The state's joint positions [rad] in the spec's order, or None if its joints differ."""
        if set(state.names) != set(self.spec.joint_names):
            return None
        index = {n: i for i, n in enumerate(state.names)}
        return np.array([state.q[index[n]] for n in self.spec.joint_names])

    def transforms(self, q: np.ndarray) -> list[tuple[str, str, np.ndarray, np.ndarray]]:
        """(parent, child, translation [m], rotation) of each link in its parent at `q` [rad]."""
        self.kin.update(q)
        out = []
        for fid, name, parent in self.links:
            pos, rot = self.kin.placement(fid)
            if parent != fmt.WORLD_FRAME:
                p_pos, p_rot = self.kin.placement(self._ids[parent])
                pos, rot = p_rot.T @ (pos - p_pos), p_rot.T @ rot
            out.append((parent, name, pos, rot))
        return out


class SceneWriter:
    """Logs the Foxglove view of each ttbot message on the channels of a Foxglove `context`."""

    def __init__(self, context: Any, spec: RobotSpec, image_every: int = 10) -> None:
        self.arm = ArmFrames(spec)
        self.image_every = image_every
        self._scene = {
            topic: channels.SceneUpdateChannel(topic, context=context)
            for topic in (fmt.SCENE_BALL, fmt.SCENE_PREDICTION, fmt.SCENE_PLAN, fmt.SCENE_RACKET)
        }
        self._tf = channels.FrameTransformsChannel(fmt.TRANSFORMS, context=context)
        self._log = channels.LogChannel(fmt.LOG, context=context)
        self._cameras: dict[str, Any] = {}
        self._context = context

    def write(self, msg: Any, log_time: int) -> None:
        """Log the Foxglove view of `msg` (received at `log_time` [ns since the epoch]), if it has one."""
        if isinstance(msg, BallObservation):
            self._entities(fmt.SCENE_BALL, log_time, [self._sphere("observed", log_time, msg.xyz)])
        elif isinstance(msg, BallPrediction):
            self._prediction(msg, log_time)
        elif isinstance(msg, PlanSummary):
            self._plan(msg, log_time)
        elif isinstance(msg, JointTrajectory):
            self._swing(msg, log_time)
        elif isinstance(msg, JointState):
            self._arm(msg, log_time)
        elif isinstance(msg, FrameSet):
            self._images(msg, log_time)
        elif isinstance(msg, TrialInfo):
            self._trial(msg, log_time)
        elif isinstance(msg, TrialEvent):
            x, y, z = msg.pos
            text = f"t = {msg.t:.3f} s: {msg.kind} at ({x:.3f}, {y:.3f}, {z:.3f}) m"
            self.log_line(log_time, "info", text, "referee")
        elif isinstance(msg, Heartbeat):
            self.log_line(log_time, "info", f"{msg.node}: {msg.status}", msg.node)
        elif isinstance(msg, ArmCommand):
            self.log_line(log_time, "warning", f"arm: {msg.command} ({msg.reason})", "operator")

    def truth(self, state: BallState, log_time: int) -> None:
        """The simulated ball's true position on `/scene/ball`."""
        self._entities(fmt.SCENE_BALL, log_time, [self._sphere("truth", log_time, state.pos)])

    def log_line(
        self, log_time: int, level: str, message: str, name: str, file: str = "", line: int = 0
    ) -> None:
        """One `Log` message; `level` is debug, info, warning, error or fatal."""
        self._log.log(
            fg.Log(
                timestamp=self._stamp(log_time),
                level=getattr(fg.LogLevel, level.capitalize(), fg.LogLevel.Unknown),
                message=message,
                name=name,
                file=file,
                line=line,
            ),
            log_time=log_time,
        )

    # ------------------------------------------------------------------ one per message class

    def _trial(self, info: TrialInfo, log_time: int) -> None:
        """A new trial: its target on the table; the last trial's hit point and swing cleared."""
        x, y = info.target
        self.log_line(log_time, "info", f"trial {info.trial}: target ({x:.2f}, {y:.2f}) m", "sim")
        stamp = self._stamp(log_time)
        target = fg.SceneEntity(
            timestamp=stamp,
            frame_id=fmt.WORLD_FRAME,
            id="target",
            cylinders=[
                fg.CylinderPrimitive(
                    pose=self._pose((x, y, 0.001)),
                    size=fg.Vector3(x=0.2, y=0.2, z=0.002),
                    bottom_scale=1.0,
                    top_scale=1.0,
                    color=self._color("target"),
                )
            ],
        )
        cleared = [
            fg.SceneEntityDeletion(timestamp=stamp, type=fg.SceneEntityDeletionType.MatchingId, id=entity)
            for entity in ("hit", "swing")
        ]
        self._scene[fmt.SCENE_PLAN].log(
            fg.SceneUpdate(deletions=cleared, entities=[target]), log_time=log_time
        )

    def _prediction(self, p: BallPrediction, log_time: int) -> None:
        if not p.times.size:
            self._delete(fmt.SCENE_PREDICTION, log_time)
            return
        stamp = self._stamp(log_time)
        path = fg.LinePrimitive(
            type=fg.LinePrimitiveLineType.LineStrip,
            thickness=0.004,
            points=[fg.Point3(x=float(x), y=float(y), z=float(z)) for x, y, z in p.samples],
            color=self._color("path"),
            pose=self._pose((0.0, 0.0, 0.0)),
        )
        picks = np.unique(np.linspace(0, p.times.size - 1, ELLIPSOIDS).round().astype(int))
        spheres = []
        for k, cov in zip(picks, position_covariances(p, p.times[picks]), strict=True):
            axes, rot = ellipsoid(cov)
            size = np.maximum(axes, 1e-4)
            spheres.append(
                fg.SpherePrimitive(
                    pose=self._pose(p.samples[k], quaternion(rot)),
                    size=fg.Vector3(x=float(size[0]), y=float(size[1]), z=float(size[2])),
                    color=self._color("sigma"),
                )
            )
        if np.all(np.isfinite(p.bounce_pos)):
            spheres.append(self._sphere_primitive(p.bounce_pos, "bounce", 0.03))
        entity = fg.SceneEntity(
            timestamp=stamp, frame_id=fmt.WORLD_FRAME, id="prediction", lines=[path], spheres=spheres
        )
        self._entities(fmt.SCENE_PREDICTION, log_time, [entity])

    def _plan(self, plan: PlanSummary, log_time: int) -> None:
        if math.isnan(plan.hit_t):
            self._delete(fmt.SCENE_PLAN, log_time, "hit")
            return
        vel = np.asarray(plan.racket_vel, dtype=np.float64)
        speed = float(np.linalg.norm(vel)) if np.all(np.isfinite(vel)) else 0.0
        arrows = []
        if speed > 0:
            # an arrow points along its pose's x axis: rotate x onto the velocity
            x = vel / speed
            helper = np.array([0.0, 0.0, 1.0]) if abs(x[2]) < 0.9 else np.array([0.0, 1.0, 0.0])
            y = np.cross(helper, x)
            y /= np.linalg.norm(y)
            rot = np.column_stack([x, y, np.cross(x, y)])
            arrows.append(
                fg.ArrowPrimitive(
                    pose=self._pose(plan.hit_pos, quaternion(rot)),
                    shaft_length=ARROW_S * speed,
                    shaft_diameter=0.008,
                    head_length=0.03,
                    head_diameter=0.02,
                    color=self._color("hit"),
                )
            )
        entity = fg.SceneEntity(
            timestamp=self._stamp(log_time),
            frame_id=fmt.WORLD_FRAME,
            id="hit",
            spheres=[self._sphere_primitive(plan.hit_pos, "hit", 0.05)],
            arrows=arrows,
        )
        self._entities(fmt.SCENE_PLAN, log_time, [entity])

    def _swing(self, traj: JointTrajectory, log_time: int) -> None:
        names = self.arm.spec.joint_names
        if set(traj.names) != set(names):
            return
        order = [traj.names.index(n) for n in names]
        pos, _ = self.arm.kin.racket_poses(traj.q[:, order])
        line = fg.LinePrimitive(
            type=fg.LinePrimitiveLineType.LineStrip,
            thickness=0.003,
            points=[fg.Point3(x=float(x), y=float(y), z=float(z)) for x, y, z in pos],
            color=self._color("swing"),
            pose=self._pose((0.0, 0.0, 0.0)),
        )
        entity = fg.SceneEntity(
            timestamp=self._stamp(log_time), frame_id=fmt.WORLD_FRAME, id="swing", lines=[line]
        )
        self._entities(fmt.SCENE_PLAN, log_time, [entity])

    def _arm(self, state: JointState, log_time: int) -> None:
        q = self.arm.q(state)
        if q is None:
            return
        stamp = self._stamp(log_time)
        transforms = [
            fg.FrameTransform(
                timestamp=stamp,
                parent_frame_id=parent,
                child_frame_id=child,
                translation=fg.Vector3(x=float(t[0]), y=float(t[1]), z=float(t[2])),
                rotation=fg.Quaternion(**dict(zip("xyzw", quaternion(r), strict=True))),
            )
            for parent, child, t, r in self.arm.transforms(q)
        ]
        self._tf.log(fg.FrameTransforms(transforms=transforms), log_time=log_time)
        pos, rot = self.arm.kin.racket_pose(q)
        blade = fg.CylinderPrimitive(  # a cylinder's axis is its z: the racket frame's third axis, the normal
            pose=self._pose(pos, quaternion(rot)),
            size=fg.Vector3(x=BLADE_DIAMETER_M, y=BLADE_DIAMETER_M, z=BLADE_THICKNESS_M),
            bottom_scale=1.0,
            top_scale=1.0,
            color=self._color("racket"),
        )
        entity = fg.SceneEntity(timestamp=stamp, frame_id=fmt.WORLD_FRAME, id="racket", cylinders=[blade])
        self._entities(fmt.SCENE_RACKET, log_time, [entity])

    def _images(self, fs: FrameSet, log_time: int) -> None:
        if (fs.seq - 1) % self.image_every:
            return
        import cv2

        from ttbot.nodes.perception_node import decode_image

        for name, data in zip(fs.cameras, fs.images, strict=True):
            image = decode_image(data)
            if image is None:
                continue
            ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 85])
            if not ok:
                continue
            if name not in self._cameras:
                self._cameras[name] = channels.CompressedImageChannel(
                    fmt.CAMERA_PREFIX + name, context=self._context
                )
            self._cameras[name].log(
                fg.CompressedImage(
                    timestamp=self._stamp(log_time), frame_id=name, data=jpeg.tobytes(), format="jpeg"
                ),
                log_time=log_time,
            )

    # ------------------------------------------------------------------ building blocks

    def _entities(self, topic: str, log_time: int, entities: list[Any]) -> None:
        self._scene[topic].log(fg.SceneUpdate(entities=entities), log_time=log_time)

    def _delete(self, topic: str, log_time: int, entity: str = "") -> None:
        kind = fg.SceneEntityDeletionType.MatchingId if entity else fg.SceneEntityDeletionType.All
        deletion = fg.SceneEntityDeletion(timestamp=self._stamp(log_time), type=kind, id=entity)
        self._scene[topic].log(fg.SceneUpdate(deletions=[deletion]), log_time=log_time)

    def _sphere(self, kind: str, log_time: int, pos: Any) -> Any:
        return fg.SceneEntity(
            timestamp=self._stamp(log_time),
            frame_id=fmt.WORLD_FRAME,
            id=kind,
            spheres=[self._sphere_primitive(pos, kind, BALL_DIAMETER_M)],
        )

    def _sphere_primitive(self, pos: Any, color: str, diameter: float) -> Any:
        return fg.SpherePrimitive(
            pose=self._pose(pos),
            size=fg.Vector3(x=diameter, y=diameter, z=diameter),
            color=self._color(color),
        )

    def _pose(self, pos: Any, quat: tuple[float, float, float, float] = IDENTITY) -> Any:
        x, y, z = (float(v) for v in pos)
        qx, qy, qz, qw = quat
        return fg.Pose(position=fg.Vector3(x=x, y=y, z=z), orientation=fg.Quaternion(x=qx, y=qy, z=qz, w=qw))

    def _color(self, kind: str) -> Any:
        r, g, b, a = COLORS[kind]
        return fg.Color(r=r, g=g, b=b, a=a)

    def _stamp(self, log_time: int) -> Any:
        return fg.Timestamp(sec=log_time // 1_000_000_000, nsec=log_time % 1_000_000_000)
