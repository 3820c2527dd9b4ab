"""One closed-loop hit trial's world: the ball, the arm under its driver, the cameras and the referee.

`TrialWorld` knows nothing of Zenoh: the lockstep simulator node
(`ttbot.nodes.sim_node`) asks it for each camera trigger's data, hands it the
commands that came back, and steps it. Sim time is the only clock.

Latency model (in sim time): a command caused by the frame triggered at t
takes effect no earlier than t + perception_s + actuation_s (the camera
exposure and transfer, detection and triangulation, then the bus and the
robot controller's cycle). The planner stamps each trajectory with the time
it should take effect (`t0`); the world applies it at max(t0, that bound), a late one
on its own clock (taken up part-way).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from perception.rig import Rig
from planning.keep_out import table_safety
from prediction.types import BallState
from robots.mujoco_driver import MujocoDriver
from robots.spec import RobotSpec
from robots.trajectory import JointState, JointTrajectory
from sim.ball import Ball
from sim.cameras import SyntheticCameraConfig, SyntheticCameras
from sim.faults import Faults, TrialFaults
from sim.referee import Referee
from sim.world import build_world
from sim.world_config import WorldConfig, sample_ball
from ttbot.config import check_range
from ttbot.errors import ConfigError, SafetyViolation

log = logging.getLogger("sim.trial")


@dataclass(frozen=True, kw_only=True)
class LatencyModel:
    """Delays, in sim time.

    Attributes:
        perception_s: from a camera trigger to its observation reaching the predictor [s].
        actuation_s: from a command being sent to it acting on the arm [s].
    """

    perception_s: float = 0.010
    actuation_s: float = 0.005

    def __post_init__(self) -> None:
        check_range(self, "perception_s", 0.0, 0.5)
        check_range(self, "actuation_s", 0.0, 0.5)

    @property
    def total_s(self) -> float:
        """Trigger to action [s]."""
        return self.perception_s + self.actuation_s


@dataclass(frozen=True, kw_only=True)
class TrialConfig:
    """A trial's settings.

    Attributes:
        max_duration_s: a trial ends at the latest after this long [s].
        latency: the latency model.
        cameras: synthetic camera imperfections.
        ball_spread: give each trial its own ball, drawn from the ball model's spreads (lift and
            restitution: `sim.world_config.sample_ball`, seeded by the trial's seed); False: every trial
            flies the mean ball.
        faults: the faults injected (`sim.faults`), drawn per trial from its seed.
    """

    max_duration_s: float = 3.0
    latency: LatencyModel = field(default_factory=LatencyModel)
    cameras: SyntheticCameraConfig = field(default_factory=SyntheticCameraConfig)
    ball_spread: bool = False
    faults: Faults = field(default_factory=Faults)

    def __post_init__(self) -> None:
        check_range(self, "max_duration_s", 0.1, 30.0)


@dataclass
class FrameData:
    """What the cameras gave at one trigger."""

    t: float
    seq: int
    pixels: dict[str, tuple[float, float] | None] | None
    images: Mapping[str, np.ndarray | None] | None  # None for a camera whose image was lost


class TrialWorld:
    """The MuJoCo world with the arm and its driver, the rig's synthetic cameras and the referee."""

    def __init__(
        self,
        robot: RobotSpec,
        rig: Rig,
        camera_mode: str,
        config: TrialConfig | None = None,
        world_config: WorldConfig | None = None,
    ) -> None:
        self.config = config or TrialConfig()
        self.robot, self.rig = robot, rig
        self.world = build_world(world_config, robot=robot)
        self.driver = MujocoDriver(self.world.model, self.world.data, robot, safety=table_safety())
        self.cameras = SyntheticCameras(
            rig, camera_mode, 0, self.config.cameras, model=self.world.model, data=self.world.data
        )
        self.camera_mode = camera_mode
        dt = self.world.model.opt.timestep
        self.steps_per_frame = max(1, round(1.0 / (rig.trigger_hz * dt)))
        self.frame_dt = self.steps_per_frame * dt
        self.referee = Referee()
        self.pending: list[tuple[float, JointTrajectory]] = []  # (when it acts [s], trajectory)
        self.rejected: list[str] = []
        self.beyond_limits_steps = 0  # physics steps with a joint outside its position limits [-]
        self.seq = 0
        self.ball_at_hit: np.ndarray | None = None
        if self.config.faults.outliers and camera_mode == "rendered":
            raise ConfigError("the outliers fault needs projected or drawn cameras (rendered: not yet)")
        self.faults = TrialFaults.draw(self.config.faults, 0, rig.names)
        self._delay_s: dict[float, float] = {}  # extra perception latency per frame trigger time [s]

    def reset(self, ball: Ball, seed: int) -> None:
        """Start a trial: the arm at rest in its ready pose, the ball released (its own drawn ball if
        `config.ball_spread`), new camera noise, clutter."""
        import mujoco

        mujoco.mj_resetData(self.world.model, self.world.data)
        mean_ball = self.world.config.ball
        if self.config.ball_spread:
            self.world.set_ball_model(sample_ball(mean_ball, np.random.default_rng([seed, 23])))
        elif self.world.ball_model is not mean_ball:
            self.world.set_ball_model(mean_ball)
        self.world.set_ball(ball.pos, ball.vel, ball.spin)
        self.driver.set_state(self.robot.q_ready)
        self.cameras.rng = np.random.default_rng(seed)
        if self.camera_mode == "drawn":
            self.cameras.new_scene()
        self.referee = Referee()
        self.pending, self.rejected = [], []
        self.beyond_limits_steps = 0
        self.seq = 0
        self.ball_at_hit = None
        self.faults = TrialFaults.draw(self.config.faults, seed, self.rig.names)
        self._delay_s = {}

    @property
    def t(self) -> float:
        """Sim time [s]."""
        return self.world.t

    def ball(self) -> BallState:
        return self.world.ball_state()

    def arm_state(self) -> JointState:
        return self.driver.state()

    def trigger(self) -> FrameData:
        """The cameras' data at the current instant (the trigger time is now), with the faults'
        lost images and false balls (`sim.faults`)."""
        b = self.world.ball_state()
        t, f = self.t, self.faults
        self.seq += 1
        if f.faults.delay_ms:
            self._delay_s[t] = f.delay_s()
        if not f.faults.any:  # the cameras alone, as without faults
            if self.camera_mode == "projected":
                return FrameData(t, self.seq, self.cameras.pixels(t, b.pos, b.vel), None)
            return FrameData(t, self.seq, None, self.cameras.frames(t, b.pos, b.vel))
        if self.camera_mode == "projected":
            pixels = self.cameras.pixels(t, b.pos, b.vel)
            for name in self.rig.names:
                cam = self.rig.camera(name)
                if f.lost(name, t):
                    pixels[name] = None
                elif (false := f.false_ball()) is not None:
                    uv = cam.project(false)[0]
                    pixels[name] = (float(uv[0]), float(uv[1])) if cam.in_view(uv[None])[0] else None
            return FrameData(t, self.seq, pixels, None)
        images: dict[str, np.ndarray | None] = {}
        if self.camera_mode == "drawn":
            for name in self.rig.names:
                if f.lost(name, t):
                    images[name] = None
                else:
                    false = f.false_ball()
                    shown = b.pos if false is None else false
                    images[name] = self.cameras.drawn_frame(name, t, shown, b.vel)
        else:
            images = {
                k: (None if f.lost(k, t) else v) for k, v in self.cameras.frames(t, b.pos, b.vel).items()
            }
        return FrameData(t, self.seq, None, images)

    def command(self, trajectory: JointTrajectory, caused_by_t: float) -> None:
        """Queue a trajectory caused by the frame triggered at `caused_by_t` [s] (latency model): it acts
        at its start `t0`, or at `caused_by_t` plus the model's latency (and the frame's `delay` fault)
        if that is later; a trajectory late to start keeps its own clock and is taken up part-way,
        where it then is, as a real arm's controller takes a late command."""
        earliest = caused_by_t + self.config.latency.total_s + self._delay_s.get(caused_by_t, 0.0)
        self.pending.append((max(trajectory.t0, earliest), trajectory))
        self.pending.sort(key=lambda p: p[0])

    def advance(self) -> None:
        """Step the physics to the next camera trigger (`steps_per_frame` of `step`)."""
        for _ in range(self.steps_per_frame):
            self.step()

    def step(self) -> None:
        """One physics step (1 ms): apply the commands now due, drive the arm, let the referee watch."""
        w = self.world
        while self.pending and self.pending[0][0] <= w.t + 1e-9:
            _, traj = self.pending.pop(0)
            try:
                self.driver.send(traj)
            except SafetyViolation as exc:
                self.rejected.append(exc.reason)
                log.warning("t = %.3f s: the safety layer rejected a command: %s", w.t, exc.reason)
        tau = self.driver.control()
        if self.faults.faults.torque_noise:
            self.driver.write_torque(self.faults.torque(tau, self.robot.tau_max))
        w.step()
        q = self.driver.joint_positions()
        if np.any(q < self.robot.q_min) or np.any(q > self.robot.q_max):
            self.beyond_limits_steps += 1
        was_hit = self.referee.hit_time is not None
        contacts = w.ball_contacts() if w.data.ncon else []
        pos = w.data.qpos[w.ball_qpos_adr : w.ball_qpos_adr + 3]
        self.referee.observe(w.t, contacts, pos)
        if not was_hit and self.referee.hit_time is not None:
            self.ball_at_hit = pos.copy()

    @property
    def done(self) -> bool:
        """The outcome is decided, or the time is up (then the referee closes the trial)."""
        if not self.referee.done and self.t >= self.config.max_duration_s:
            self.referee.time_out()
        return self.referee.done

    def close(self) -> None:
        self.cameras.close()
