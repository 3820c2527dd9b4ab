"""The MuJoCo table-tennis world: floor, ITTF table, net, ball, and a slot for the arm.

The scene is written by `sim.mjcf` from a `WorldConfig` (`sim.world_config`) and compiled here
(`build_world`), with the arm when one is given; `World` steps it.

The ball flies by the identified ball model (`prediction.coefficients.DEFAULT`, the file
prediction/models/ball.toml that the predictor loads too): MuJoCo's own fluid model is off
(option density and viscosity 0, so no body gets fluid forces) and `World.step` applies the
model's aerodynamic force (drag, Stokes drag, saturating Magnus lift) and spin-decay torque on the
ball through `data.xfrc_applied` before every physics step. Google DeepMind's published MuJoCo
ball (fluidcoef "0.235 0.25 0 1 1") curves a spinning ball several times too much against real
elite shots; their contact settings are kept as the starting point (1 ms implicitfast steps,
elliptic cones, solimp "0.98 0.99 0.001").

The table bounce is the model's own (`WorldConfig.table_bounce` "model"): `World.step` finds the
step in which the falling ball's bottom crosses the playing surface over the table and bounces it
there by `prediction.single.bounce_one` with the world's ball model (`World.ball_model`, so a drawn
ball's restitution applies), flying it on for the rest of the step; MuJoCo's soft elliptic-cone
contact bounces sliding impacts too dead (a restitution of ~0.86 instead of 0.958 on the balls of
play). The ball-table contact, tuned to the model's bounce by `sim.contact_fit`, stays as the
fallback for what the exact bounce leaves out: edge hits, a ball settling or rolling on the table
(vertical speed under `table_bounce_min_speed_mps`), or all bounces with table_bounce "contact".
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from prediction.coefficients import PhysicsConfig
from prediction.single import air_acceleration, bounce_one, flight_constants
from prediction.table import BALL_RADIUS_M, HALF_LENGTH_M, HALF_WIDTH_M
from prediction.types import BallState
from sim.mjcf import build_spec
from sim.world_config import WorldConfig
from ttbot.errors import ConfigError

if TYPE_CHECKING:
    from robots.spec import RobotSpec

FloatArray = NDArray[np.float64]


def _rotate(q: list[float], v: list[float]) -> list[float]:
    """v [3] rotated by the unit quaternion q = (w, x, y, z): v + q_w t + q_v x t with t = 2 q_v x v
    (a free joint's angular velocity is in the body frame; R(q) b is the world-frame spin)."""
    q0, q1, q2, q3 = q
    x, y, z = v
    tx, ty, tz = 2.0 * (q2 * z - q3 * y), 2.0 * (q3 * x - q1 * z), 2.0 * (q1 * y - q2 * x)
    return [x + q0 * tx + q2 * tz - q3 * ty, y + q0 * ty + q3 * tx - q1 * tz, z + q0 * tz + q1 * ty - q2 * tx]


class World:
    """A compiled MuJoCo world with ball accessors; `step` flies the ball by `ball_model`.

    Attributes:
        model: the compiled `mujoco.MjModel`.
        data: its `mujoco.MjData`.
        config: the `WorldConfig` it was built from.
        robot: the attached arm's spec, or None.
        ball_model: the ball model now flown and bounced (`config.ball` or a variant: `set_ball_model`).
        aero: apply the ball model's aerodynamics in `step` (False: MuJoCo alone, e.g. to tune contacts).
        exact_bounce: bounce the ball on the table by the ball model in `step` (config.table_bounce
            "model"); False leaves the bounce to MuJoCo's ball-table contact.
        last_table_bounce: (time [s], ball centre [m]) of the last exact table bounce since `set_ball`.
    """

    def __init__(self, model: mujoco.MjModel, config: WorldConfig, robot: RobotSpec | None) -> None:
        self.model = model
        self.data = mujoco.MjData(model)
        self.config = config
        self.robot = robot
        self.ball_body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "ball")
        self.ball_geom = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "ball")
        self.table_pair = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_PAIR, "ball_table")
        joint = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "ball_free")
        self._qpos = self.ball_qpos_adr = int(model.jnt_qposadr[joint])
        self._qvel = self.ball_qvel_adr = int(model.jnt_dofadr[joint])
        # live views into MuJoCo's state (valid as long as `data`)
        self._quat = self.data.qpos[self._qpos + 3 : self._qpos + 7]
        self._vel6 = self.data.qvel[self._qvel : self._qvel + 6]
        self._xfrc = self.data.xfrc_applied[self.ball_body]
        self._bad_qacc = self.data.warning[mujoco.mjtWarning.mjWARN_BADQACC]
        self.aero = True
        self.exact_bounce = config.table_bounce == "model"
        self.last_table_bounce: tuple[float, FloatArray] | None = None
        self._dt = float(model.opt.timestep)
        self._min_vz = config.table_bounce_min_speed_mps
        self.set_ball_model(config.ball)
        mujoco.mj_forward(model, self.data)

    def set_ball_model(self, ball: PhysicsConfig) -> None:
        """Fly and bounce `ball` from now on (e.g. a per-trial variant from `sample_ball`): its
        aerodynamics and spin decay in `step`, its restitution and friction in the ball-table contact
        (model.pair_solref / pair_friction, through the config's tuned maps). Mass and inertia stay
        those the world was compiled with."""
        self.ball_model = ball
        self._air = flight_constants(ball)
        mass = float(self.model.body_mass[self.ball_body])
        self._mass = mass
        self._spin_torque = -float(self.model.body_inertia[self.ball_body][0]) * ball.k_spin_decay
        self.model.pair_solref[self.table_pair] = self.config.table_solref(ball)
        mu = self.config.table_friction(ball)
        self.model.pair_friction[self.table_pair][:2] = mu

    @property
    def t(self) -> float:
        """Simulation time [s]."""
        return float(self.data.time)

    def geom_name(self, geom_id: int) -> str:
        """The name of geom `geom_id` ('' if unnamed)."""
        return mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_GEOM, geom_id) or ""

    def set_ball(self, pos: ArrayLike, vel: ArrayLike, spin: ArrayLike) -> None:
        """Place the ball: centre [m], velocity [m/s], spin (world-frame angular velocity) [rad/s]."""
        p, v, w = (np.asarray(a, dtype=np.float64).reshape(3) for a in (pos, vel, spin))
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(v)) and np.all(np.isfinite(w))):
            raise ConfigError(f"ball state must be finite: pos={p}, vel={v}, spin={w}")
        qp, qv = self._qpos, self._qvel
        self.data.qpos[qp : qp + 3] = p
        self.data.qpos[qp + 3 : qp + 7] = (1.0, 0.0, 0.0, 0.0)
        self.data.qvel[qv : qv + 3] = v
        self.data.qvel[qv + 3 : qv + 6] = w  # identity orientation: body frame == world frame
        self.data.qacc_warmstart[qv : qv + 6] = 0.0
        self.last_table_bounce = None
        self.apply_air()
        mujoco.mj_forward(self.model, self.data)
        self._bad_qacc.number = 0

    @property
    def diverged(self) -> bool:
        """Whether MuJoCo reset the simulation since `set_ball`: an acceleration was not finite or above
        1e10 (`mjWARN_BADQACC`, e.g. a ball launched at 1e5 m/s), and the simulation went on from
        MuJoCo's initial state (the ball at rest at its default place), not from the ball's flight."""
        return bool(self._bad_qacc.number)

    def ball_state(self) -> BallState:
        """The ball's state now; spin is rotated from MuJoCo's body frame into the world frame."""
        qp, qv = self._qpos, self._qvel
        spin_world = np.array(_rotate(self._quat.tolist(), self._vel6[3:].tolist()))
        return BallState(
            t=self.t, pos=self.data.qpos[qp : qp + 3], vel=self.data.qvel[qv : qv + 3], spin=spin_world
        )

    def apply_air(self) -> None:
        """Set the ball's applied wrench (data.xfrc_applied, world frame) for its state now: the ball
        model's aerodynamic force m a_air(v, w) and the spin-decay torque -I k_w w (0 if not `aero`)."""
        if not self.aero:
            self._xfrc[:] = 0.0
            return
        vx, vy, vz = self._vel6[:3].tolist()
        wx, wy, wz = _rotate(self._quat.tolist(), self._vel6[3:].tolist())
        ax, ay, az = air_acceleration(vx, vy, vz, wx, wy, wz, self._air)
        m, k = self._mass, self._spin_torque
        self._xfrc[:] = (m * ax, m * ay, m * az, k * wx, k * wy, k * wz)

    def step(self, n: int = 1) -> None:
        """Advance the physics by `n` timesteps, the ball's air force and spin-decay torque set for the
        state at the start of each; with `exact_bounce`, a step in which the ball falls onto the table
        bounces it by the ball model (`_table_bounce`)."""
        model, data = self.model, self.data
        if not self.aero and not self.exact_bounce:
            self._xfrc[:] = 0.0
            mujoco.mj_step(model, data, nstep=n)
            return
        qp, qv = self._qpos, self._qvel
        r = BALL_RADIUS_M
        for _ in range(n):
            self.apply_air()
            z0 = float(data.qpos[qp + 2])
            if self.exact_bounce and z0 >= r:
                before = [*data.qpos[qp : qp + 3].tolist(), *data.qvel[qv : qv + 3].tolist()]
                mujoco.mj_step(model, data)
                if data.qpos[qp + 2] < r and data.qvel[qv + 2] < -self._min_vz:
                    self._table_bounce(before)
            else:
                mujoco.mj_step(model, data)

    def _table_bounce(self, before: list[float]) -> None:
        """The step from `before` (position, velocity) took the ball's bottom through the table's
        surface: if it crossed over the table, bounce the ball at the crossing by `bounce_one` with
        `ball_model` and fly it on for the rest of the step (the step's own acceleration kept)."""
        data, qp, qv, r, dt = self.data, self._qpos, self._qvel, BALL_RADIUS_M, self._dt
        p1, v1 = data.qpos[qp : qp + 3].tolist(), data.qvel[qv : qv + 3].tolist()
        f = (before[2] - r) / (before[2] - p1[2])  # share of the step before the crossing
        pc = [before[i] + f * (p1[i] - before[i]) for i in range(3)]
        if abs(pc[0]) > HALF_LENGTH_M or abs(pc[1]) > HALF_WIDTH_M:
            return  # off the table (an edge hit): MuJoCo's contact
        vc = [before[3 + i] + f * (v1[i] - before[3 + i]) for i in range(3)]
        q = self._quat.tolist()
        out = bounce_one([*vc, *_rotate(q, data.qvel[qv + 3 : qv + 6].tolist())], self.ball_model)
        rest = (1.0 - f) * dt
        acc = [(v1[i] - before[3 + i]) / dt for i in range(3)]
        for i in range(3):
            data.qvel[qv + i] = out[i] + acc[i] * rest
            data.qpos[qp + i] = pc[i] + out[i] * rest
        data.qpos[qp + 2] = r + max(out[2] * rest, 0.0) + 1e-7  # above the surface: no active contact
        data.qvel[qv + 3 : qv + 6] = _rotate([q[0], -q[1], -q[2], -q[3]], out[3:6])  # back: b = R^T w
        # data.contact: the ball touching the table at the crossing (as MuJoCo's contact would list it,
        # for `ball_contacts` and callers that look at data.ncon); the next mj_step recomputes it
        after = data.qpos[qp : qp + 3].copy()
        data.qpos[qp : qp + 3] = (pc[0], pc[1], r - 1e-6)
        mujoco.mj_kinematics(self.model, data)
        mujoco.mj_collision(self.model, data)
        data.qpos[qp : qp + 3] = after
        self.last_table_bounce = (float(data.time) - (1.0 - f) * dt, np.array(pc))

    def ball_contacts(self) -> list[tuple[str, FloatArray]]:
        """Names of the geoms the ball touches now, with the contact positions [m] (after an exact table
        bounce, `step`, the table at the bounce point)."""
        out = []
        for i in range(self.data.ncon):
            con = self.data.contact[i]
            if con.geom1 == self.ball_geom or con.geom2 == self.ball_geom:
                other = con.geom2 if con.geom1 == self.ball_geom else con.geom1
                out.append((self.geom_name(int(other)), np.array(con.pos)))
        return out


def build_world(config: WorldConfig | None = None, robot: RobotSpec | None = None) -> World:
    """Compile the world (and the arm when `robot` is given)."""
    config = config or WorldConfig()
    spec = build_spec(config, robot)
    try:
        model = spec.compile()
    except Exception as exc:  # mujoco raises ValueError with the compiler's message
        raise ConfigError(f"the MuJoCo world does not compile: {exc}") from exc
    return World(model, config, robot)
