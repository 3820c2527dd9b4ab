"""The MuJoCo table-tennis world: floor, ITTF table, net, ball, and a slot for the arm.

The scene is written as MJCF (readable, diffable) from a `WorldConfig`, compiled
through `mujoco.MjSpec` so that an arm (`robots.mujoco_model.attach_arm`) can be
attached before compiling. World frame as in DESIGN.md: origin at the centre of
the playing surface, x toward the opponent, z up; the floor is at z = -0.76 m.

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

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from prediction.coefficients import DEFAULT, PhysicsConfig
from prediction.single import air_acceleration, bounce_one, flight_constants
from prediction.table import (
    BALL_RADIUS_M,
    HALF_LENGTH_M,
    HALF_WIDTH_M,
    NET_HEIGHT_M,
    NET_LENGTH_M,
    TABLE_HEIGHT_M,
)
from prediction.types import BallState
from ttbot.config import check, check_positive, check_range
from ttbot.errors import ConfigError

if TYPE_CHECKING:
    from robots.spec import RobotSpec

FloatArray = NDArray[np.float64]
TABLE_THICKNESS_M = 0.03  # top board thickness [m]
RESTITUTION_SPEEDS_MPS = (1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0)
"""Normal impact speeds [m/s] over which a ball model's restitution is averaged for the contact."""


def mean_restitution(ball: PhysicsConfig) -> float:
    """The ball model's normal restitution [-] averaged over normal impacts of 1-4 m/s."""
    return float(
        np.mean(np.interp(RESTITUTION_SPEEDS_MPS, ball.restitution_speeds_mps, ball.restitution_values))
    )


@dataclass(frozen=True, kw_only=True)
class WorldConfig:
    """Physical parameters of the MuJoCo world (SI units).

    The table bounce is exact by default (`table_bounce` "model", see the module docstring): on 40
    launcher balls each of the amateur, topspin and backspin distributions the velocity 4 ms after the
    first bounce differs from the ball model's (`prediction.physics.rollout` from the state 3 ms
    before it) by a median of 0.002 m/s (90th percentile 0.004), against 0.15-0.34 m/s (0.35-0.58)
    with MuJoCo's contact; the restitution is the model's (0.95 measured that way, model 0.95, against
    0.87-0.92 with the contact).

    The ball-table contact (the fallback, or every bounce with `table_bounce` "contact") was fitted by
    `sim.contact_fit` (python -m sim.contact_fit): over 136 impacts (normal speeds 1-4 m/s, the ball
    moving at 0-5 m/s along the table, the contact point slipping at 0.5-8 m/s forward, back and
    sideways: topspin kicks, backspin checks) MuJoCo's bounce differs from the model's
    (`prediction.physics.bounce`, the identified ball: restitution 0.958, slip gain 0.415, friction
    0.286, spin coupling 0.856) by a median (90th percentile) of 0.017 (0.14) in restitution, 0.047
    (0.15) m/s in the outgoing tangential velocity, 3.2 (11) rad/s in the outgoing spin and 0.08 (0.31)
    m/s in the outgoing velocity. A ball without slip comes back with restitution 0.964-0.97 (the
    model's 0.958: the damping is a compromise, because MuJoCo's soft elliptic cone lowers the
    restitution of sliding impacts, down to ~0.6 at 1 m/s with 8 m/s of slip, where a friction strong
    enough to reach the rolling limit raises the normal force early in the contact). MuJoCo's ball is
    rigid: its friction removes at most the rolling limit 0.4 of the slip (the model's slip gain 0.415)
    and couples spin to it as a rigid ball; the soft contact's smaller effective radius under
    penetration makes the spin after the bounce agree to a few percent nonetheless (a median of 3
    rad/s). impratio has no effect. Restitutions below 0.86 (`sample_ball` clips at 0.8) bounce at
    0.86-0.87: above ~80 1/s of damping MuJoCo's restitution stops falling at normal speeds over 3 m/s.

    Attributes:
        timestep_s: integration step [s].
        ball: the ball model the world flies (aerodynamics, spin decay, gravity, mass and inertia) and
            bounces (exactly, or through the contact: restitution through `ball_table_damping_map`,
            the Coulomb cap through `ball_table_friction_scale`).
        table_bounce: "model": `World.step` bounces the ball on the table by the ball model's
            `bounce_one`; "contact": MuJoCo's ball-table contact bounces it.
        table_bounce_min_speed_mps: slower falls onto the table [m/s] (a ball settling or rolling) are
            left to the contact.
        impratio: MuJoCo's frictional-to-normal impedance ratio of elliptic cones [-]. With solimp
            0.98-0.99 the friction rows' regularisation is already ~1 % of their inverse inertia, so
            the friction is set by its reference damping (`ball_table_friction_damping`) and the bounce
            hardly changes with impratio (10 or 100 move the match's medians by < 0.005); left at 1.
        ball_table_stiffness: ball-table contact stiffness [N/m per kg] (solref[0] = -stiffness).
        ball_table_damping_map: (restitution [-], contact damping [1/s]) pairs, increasing in
            restitution: the damping (-solref[1]) that best bounces a ball of that restitution (fitted
            by `sim.contact_fit` over its impacts; linearly interpolated, clamped at the ends).
        ball_table_friction_damping: reference damping of the contact's friction rows [1/s]
            (solreffriction = (0, -damping)): how fast friction removes the contact point's slip.
        ball_table_friction_scale: MuJoCo's sliding friction = this times the ball model's `friction`.
        ball_table_solimp: contact solimp [-].
        ball_net_solref: contact solref ball-net (time constant [s], damping ratio [-]); the net absorbs.
        ball_floor_solref: contact solref ball-floor (time constant [s], damping ratio [-]).
    """

    timestep_s: float = 0.001
    ball: PhysicsConfig = DEFAULT
    table_bounce: str = "model"
    table_bounce_min_speed_mps: float = 0.1
    impratio: float = 1.0
    ball_table_stiffness: float = 1_000_000.0
    ball_table_damping_map: tuple[tuple[float, float], ...] = (
        (0.86, 76.22), (0.88, 64.21), (0.90, 52.36), (0.93, 34.93), (0.96, 17.46), (0.99, 0.74),
    )  # fmt: skip
    ball_table_friction_damping: float = 620.5
    ball_table_friction_scale: float = 0.993
    ball_table_solimp: tuple[float, float, float] = (0.98, 0.99, 0.001)
    ball_net_solref: tuple[float, float] = (0.002, 1.0)
    ball_floor_solref: tuple[float, float] = (0.004, 0.3)

    def __post_init__(self) -> None:
        check_positive(self, "timestep_s", "impratio", "ball_table_stiffness")
        check_range(self, "timestep_s", 1e-5, 0.005)
        check_range(self, "table_bounce_min_speed_mps", 0.0, 5.0)
        check(
            self.table_bounce in ("model", "contact"),
            self,
            "table_bounce",
            "'model' or 'contact'",
            self.table_bounce,
        )
        check_range(self, "ball_table_friction_damping", 0.0, 1e4)
        check_range(self, "ball_table_friction_scale", 0.0, 5.0)
        check(isinstance(self.ball, PhysicsConfig), self, "ball", "a PhysicsConfig", self.ball)
        dm = self.ball_table_damping_map
        check(
            len(dm) >= 2
            and all(len(p) == 2 and 0 < p[0] <= 1 and p[1] >= 0 for p in dm)
            and all(b[0] > a[0] for a, b in zip(dm, dm[1:], strict=False)),
            self,
            "ball_table_damping_map",
            "(restitution in (0, 1], damping >= 0) pairs, >= 2, increasing in restitution",
            dm,
        )
        check(
            len(self.ball_table_solimp) == 3, self, "ball_table_solimp", "3 numbers", self.ball_table_solimp
        )
        values = [*self.ball_table_solimp, *self.ball_net_solref, *self.ball_floor_solref]
        check(bool(np.all(np.isfinite(values))), self, "contact parameters", "finite", values)

    def table_damping(self, ball: PhysicsConfig | None = None) -> float:
        """Ball-table contact damping [1/s] that bounces `ball` (default `self.ball`) with its restitution."""
        e = mean_restitution(ball or self.ball)
        es, bs = zip(*self.ball_table_damping_map, strict=True)
        return float(np.interp(e, es, bs))

    def table_solref(self, ball: PhysicsConfig | None = None) -> tuple[float, float]:
        """Ball-table solref (-stiffness [N/m per kg], -damping [1/s]) for `ball` (default `self.ball`)."""
        return (-self.ball_table_stiffness, -self.table_damping(ball))

    def table_friction(self, ball: PhysicsConfig | None = None) -> float:
        """MuJoCo's ball-table sliding friction [-] for `ball` (default `self.ball`)."""
        return self.ball_table_friction_scale * (ball or self.ball).friction


def sample_ball(
    cfg: PhysicsConfig, rng: np.random.Generator, lift_clip: tuple[float, float] = (0.5, 1.5)
) -> PhysicsConfig:
    """One real ball's variant of the model `cfg`, drawn from its spreads (a per-trial ball).

    The lift (slope and asymptote together) is scaled by a log-normal factor of mean 1 and relative
    standard deviation `cfg.lift_spread`, clipped to `lift_clip`; the restitution table is shifted by
    a normal of standard deviation `cfg.restitution_spread`, each value clipped to [0.8, 0.99]. The
    variant's own spreads are 0 (it is one ball).
    """
    sigma = math.sqrt(math.log1p(cfg.lift_spread**2))
    factor = float(np.clip(math.exp(rng.normal(-0.5 * sigma**2, sigma)) if sigma else 1.0, *lift_clip))
    shift = float(rng.normal(0.0, cfg.restitution_spread)) if cfg.restitution_spread else 0.0
    return dataclasses.replace(
        cfg,
        lift_slope=cfg.lift_slope * factor,
        lift_max=cfg.lift_max * factor,
        restitution_values=tuple(float(np.clip(e + shift, 0.8, 0.99)) for e in cfg.restitution_values),
        restitution_spread=0.0,
        lift_spread=0.0,
    )


def _fmt(values: tuple[float, ...] | list[float]) -> str:
    return " ".join(f"{v:.9g}" for v in values)


def scene_xml(config: WorldConfig) -> str:
    """The world's MJCF (without the arm)."""
    c, b = config, config.ball
    solref, mu = _fmt(c.table_solref()), f"{c.table_friction():.9g}"
    hx, hy, th = HALF_LENGTH_M, HALF_WIDTH_M, TABLE_THICKNESS_M
    leg_h = (TABLE_HEIGHT_M - th) / 2
    legs = "\n".join(
        f'<geom name="leg{i}" type="box" size="0.03 0.03 {leg_h:.4f}" pos="{sx * (hx - 0.2):.3f} '
        f'{sy * (hy - 0.15):.3f} {-th - leg_h:.4f}" material="steel" contype="0" conaffinity="0"/>'
        for i, (sx, sy) in enumerate([(1, 1), (1, -1), (-1, 1), (-1, -1)])
    )
    lw = 0.01  # white line half-width [m] (ITTF: 20 mm edge lines, 3 mm centre line)
    lines = (
        f'<geom name="line_side_l" type="box" size="{hx} {lw} 0.0002" pos="0 {hy - lw} 0.0002" {_VIS}/>'
        f'<geom name="line_side_r" type="box" size="{hx} {lw} 0.0002" pos="0 {-hy + lw} 0.0002" {_VIS}/>'
        f'<geom name="line_end_o" type="box" size="{lw} {hy} 0.0002" pos="{hx - lw} 0 0.0002" {_VIS}/>'
        f'<geom name="line_end_r" type="box" size="{lw} {hy} 0.0002" pos="{-hx + lw} 0 0.0002" {_VIS}/>'
        f'<geom name="line_centre" type="box" size="{hx} 0.0015 0.0002" pos="0 0 0.0002" {_VIS}/>'
    )
    net_half_h = NET_HEIGHT_M / 2
    return f"""
<mujoco model="ttbot_world">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{c.timestep_s:.9g}" integrator="implicitfast" cone="elliptic" impratio="{c.impratio:.9g}"
          gravity="0 0 {-b.gravity_mps2:.9g}" density="0" viscosity="0"/>
  <visual>
    <global offwidth="1280" offheight="960"/>
    <quality shadowsize="4096"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.32 0.30 0.28" rgb2="0.28 0.26 0.24"
             width="512" height="512"/>
    <material name="floor" texture="grid" texrepeat="12 12" reflectance="0.05"/>
    <material name="table" rgba="0.05 0.18 0.42 1"/>
    <material name="white" rgba="0.95 0.95 0.95 1"/>
    <material name="net" rgba="0.1 0.1 0.1 0.6"/>
    <material name="steel" rgba="0.25 0.25 0.28 1"/>
    <material name="ball" rgba="1.0 0.45 0.05 1"/>
  </asset>
  <worldbody>
    <light name="key" pos="0 -2 4" dir="0 0.4 -1" diffuse="0.6 0.6 0.6" castshadow="true"/>
    <light name="fill" pos="-3 2 3" dir="0.6 -0.4 -0.7" diffuse="0.3 0.3 0.3" castshadow="false"/>
    <geom name="floor" type="plane" size="8 6 0.1" pos="0 0 {-TABLE_HEIGHT_M}" material="floor"/>
    <geom name="table" type="box" size="{hx} {hy} {th / 2}" pos="0 0 {-th / 2}" material="table"/>
    {lines}
    {legs}
    <geom name="net" type="box" size="0.002 {NET_LENGTH_M / 2} {net_half_h}" pos="0 0 {net_half_h}"
          material="net"/>
    <geom name="net_post_l" type="cylinder" size="0.01 {net_half_h}" pos="0 {NET_LENGTH_M / 2} {net_half_h}"
          material="steel" contype="0" conaffinity="0"/>
    <geom name="net_post_r" type="cylinder" size="0.01 {net_half_h}" pos="0 {-NET_LENGTH_M / 2} {net_half_h}"
          material="steel" contype="0" conaffinity="0"/>
    <camera name="broadcast" pos="-3.6 -2.4 1.4" xyaxes="0.6 -0.8 0 0.247 0.185 0.952" fovy="45"/>
    <camera name="side" pos="0 -4.0 0.9" xyaxes="1 0 0 0 0.2 1" fovy="45"/>
    <camera name="top" pos="0 0 5.0" xyaxes="1 0 0 0 1 0" fovy="45"/>
    <camera name="robot_view" pos="-3.2 0 1.2" xyaxes="0 -1 0 0.3 0 1" fovy="50"/>
    <body name="ball" pos="1.2 0 0.3">
      <freejoint name="ball_free"/>
      <inertial pos="0 0 0" mass="{b.ball_mass_kg:.9g}" diaginertia="{_fmt([b.ball_inertia_kgm2] * 3)}"/>
      <geom name="ball" type="sphere" size="{BALL_RADIUS_M}" material="ball" contype="1" conaffinity="1"
            condim="3" priority="1" friction="{mu} 0.005 0.0001" solref="{solref}"
            solimp="{_fmt(c.ball_table_solimp)}"/>
    </body>
  </worldbody>
  <contact>
    <pair name="ball_table" geom1="ball" geom2="table" condim="3" friction="{mu} {mu} 0.005 0.0001 0.0001"
          solref="{solref}" solreffriction="0 {-c.ball_table_friction_damping:.9g}"
          solimp="{_fmt(c.ball_table_solimp)}"/>
    <pair name="ball_net" geom1="ball" geom2="net" condim="3" friction="0.3 0.3 0.005 0.0001 0.0001"
          solref="{_fmt(c.ball_net_solref)}"/>
    <pair name="ball_floor" geom1="ball" geom2="floor" condim="3" friction="0.5 0.5 0.005 0.0001 0.0001"
          solref="{_fmt(c.ball_floor_solref)}"/>
    <exclude body1="world" body2="ball"/>
  </contact>
</mujoco>
"""


_VIS = 'material="white" contype="0" conaffinity="0"'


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


def build_spec(config: WorldConfig | None = None, robot: RobotSpec | None = None) -> mujoco.MjSpec:
    """The world's `MjSpec`, with the arm attached when `robot` is given."""
    spec = mujoco.MjSpec.from_string(scene_xml(config or WorldConfig()))
    if robot is not None:
        from robots.mujoco_model import attach_arm

        attach_arm(spec, robot)
    return spec


def build_world(config: WorldConfig | None = None, robot: RobotSpec | None = None) -> World:
    """Compile the world (and the arm when `robot` is given)."""
    config = config or WorldConfig()
    spec = build_spec(config, robot)
    try:
        model = spec.compile()
    except Exception as exc:  # mujoco raises ValueError with the compiler's message
        raise ConfigError(f"the MuJoCo world does not compile: {exc}") from exc
    return World(model, config, robot)
