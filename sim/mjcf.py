"""The MJCF writer of the MuJoCo world: floor, ITTF table, net, cameras and ball (SI units, [m]).

The scene is written as MJCF (readable, diffable) from a `WorldConfig` and compiled through
`mujoco.MjSpec` (`build_spec`) so that an arm (`robots.mujoco_model.attach_arm`) can be attached
before compiling. World frame as in DESIGN.md: origin at the centre of the playing surface, x toward
the opponent, z up; the floor is at z = -0.76 m.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import mujoco

from prediction.table import (
    BALL_RADIUS_M,
    HALF_LENGTH_M,
    HALF_WIDTH_M,
    NET_HEIGHT_M,
    NET_LENGTH_M,
    TABLE_HEIGHT_M,
)
from sim.world_config import WorldConfig

if TYPE_CHECKING:
    from robots.spec import RobotSpec

TABLE_THICKNESS_M = 0.03  # top board thickness [m]
LINE_HALF_WIDTH_M = 0.01  # white line half-width [m] (ITTF: 20 mm edge lines, 3 mm centre line)
_VIS = 'material="white" contype="0" conaffinity="0"'


def _fmt(values: tuple[float, ...] | list[float]) -> str:
    return " ".join(f"{v:.9g}" for v in values)


def _options_xml(c: WorldConfig) -> str:
    """The compiler and the physics options: the timestep [s], elliptic cones, gravity [m/s^2] the
    ball model's, MuJoCo's fluid model off (density and viscosity 0: `World.step` flies the ball)."""
    return f"""\
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{c.timestep_s:.9g}" integrator="implicitfast" cone="elliptic" impratio="{c.impratio:.9g}"
          gravity="0 0 {-c.ball.gravity_mps2:.9g}" density="0" viscosity="0"/>"""


_LOOKS_XML = """\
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
  </asset>"""
"""The render settings (offscreen size [px], shadows, headlight) and the materials."""

_LIGHTS_XML = """\
    <light name="key" pos="0 -2 4" dir="0 0.4 -1" diffuse="0.6 0.6 0.6" castshadow="true"/>
    <light name="fill" pos="-3 2 3" dir="0.6 -0.4 -0.7" diffuse="0.3 0.3 0.3" castshadow="false"/>"""

_CAMERAS_XML = """\
    <camera name="broadcast" pos="-3.6 -2.4 1.4" xyaxes="0.6 -0.8 0 0.247 0.185 0.952" fovy="45"/>
    <camera name="side" pos="0 -4.0 0.9" xyaxes="1 0 0 0 0.2 1" fovy="45"/>
    <camera name="top" pos="0 0 5.0" xyaxes="1 0 0 0 1 0" fovy="45"/>
    <camera name="robot_view" pos="-3.2 0 1.2" xyaxes="0 -1 0 0.3 0 1" fovy="50"/>"""
"""The named viewpoints (positions [m], vertical fields of view [deg]) for rendering."""


def _table_lines_xml() -> str:
    """The white lines on the playing surface (visual only): the side and end lines, the centre line."""
    hx, hy, lw = HALF_LENGTH_M, HALF_WIDTH_M, LINE_HALF_WIDTH_M
    return (
        f'<geom name="line_side_l" type="box" size="{hx} {lw} 0.0002" pos="0 {hy - lw} 0.0002" {_VIS}/>'
        f'<geom name="line_side_r" type="box" size="{hx} {lw} 0.0002" pos="0 {-hy + lw} 0.0002" {_VIS}/>'
        f'<geom name="line_end_o" type="box" size="{lw} {hy} 0.0002" pos="{hx - lw} 0 0.0002" {_VIS}/>'
        f'<geom name="line_end_r" type="box" size="{lw} {hy} 0.0002" pos="{-hx + lw} 0 0.0002" {_VIS}/>'
        f'<geom name="line_centre" type="box" size="{hx} 0.0015 0.0002" pos="0 0 0.0002" {_VIS}/>'
    )


def _table_legs_xml() -> str:
    """The table's four legs (visual only), from the floor to the underside of the top board."""
    hx, hy, th = HALF_LENGTH_M, HALF_WIDTH_M, TABLE_THICKNESS_M
    leg_h = (TABLE_HEIGHT_M - th) / 2
    return "\n".join(
        f'<geom name="leg{i}" type="box" size="0.03 0.03 {leg_h:.4f}" pos="{sx * (hx - 0.2):.3f} '
        f'{sy * (hy - 0.15):.3f} {-th - leg_h:.4f}" material="steel" contype="0" conaffinity="0"/>'
        for i, (sx, sy) in enumerate([(1, 1), (1, -1), (-1, 1), (-1, -1)])
    )


def _table_and_net_xml() -> str:
    """The floor, the table top (its surface at z = 0) with its lines and legs, the net and its posts."""
    hx, hy, th = HALF_LENGTH_M, HALF_WIDTH_M, TABLE_THICKNESS_M
    net_half_h = NET_HEIGHT_M / 2
    return f"""\
    <geom name="floor" type="plane" size="8 6 0.1" pos="0 0 {-TABLE_HEIGHT_M}" material="floor"/>
    <geom name="table" type="box" size="{hx} {hy} {th / 2}" pos="0 0 {-th / 2}" material="table"/>
    {_table_lines_xml()}
    {_table_legs_xml()}
    <geom name="net" type="box" size="0.002 {NET_LENGTH_M / 2} {net_half_h}" pos="0 0 {net_half_h}"
          material="net"/>
    <geom name="net_post_l" type="cylinder" size="0.01 {net_half_h}" pos="0 {NET_LENGTH_M / 2} {net_half_h}"
          material="steel" contype="0" conaffinity="0"/>
    <geom name="net_post_r" type="cylinder" size="0.01 {net_half_h}" pos="0 {-NET_LENGTH_M / 2} {net_half_h}"
          material="steel" contype="0" conaffinity="0"/>"""


def _ball_xml(c: WorldConfig) -> str:
    """The ball on its free joint: the ball model's mass [kg] and inertia [kg m^2], and the ball-table
    contact's friction and solver parameters on its geom."""
    b = c.ball
    solref, mu = _fmt(c.table_solref()), f"{c.table_friction():.9g}"
    return f"""\
    <body name="ball" pos="1.2 0 0.3">
      <freejoint name="ball_free"/>
      <inertial pos="0 0 0" mass="{b.ball_mass_kg:.9g}" diaginertia="{_fmt([b.ball_inertia_kgm2] * 3)}"/>
      <geom name="ball" type="sphere" size="{BALL_RADIUS_M}" material="ball" contype="1" conaffinity="1"
            condim="3" priority="1" friction="{mu} 0.005 0.0001" solref="{solref}"
            solimp="{_fmt(c.ball_table_solimp)}"/>
    </body>"""


def _contacts_xml(c: WorldConfig) -> str:
    """The ball's contact pairs with the table (the config's fitted contact), the net and the floor."""
    solref, mu = _fmt(c.table_solref()), f"{c.table_friction():.9g}"
    return f"""\
  <contact>
    <pair name="ball_table" geom1="ball" geom2="table" condim="3" friction="{mu} {mu} 0.005 0.0001 0.0001"
          solref="{solref}" solreffriction="0 {-c.ball_table_friction_damping:.9g}"
          solimp="{_fmt(c.ball_table_solimp)}"/>
    <pair name="ball_net" geom1="ball" geom2="net" condim="3" friction="0.3 0.3 0.005 0.0001 0.0001"
          solref="{_fmt(c.ball_net_solref)}"/>
    <pair name="ball_floor" geom1="ball" geom2="floor" condim="3" friction="0.5 0.5 0.005 0.0001 0.0001"
          solref="{_fmt(c.ball_floor_solref)}"/>
    <exclude body1="world" body2="ball"/>
  </contact>"""


def scene_xml(config: WorldConfig) -> str:
    """The world's MJCF (without the arm)."""
    return f"""
<mujoco model="ttbot_world">
{_options_xml(config)}
{_LOOKS_XML}
  <worldbody>
{_LIGHTS_XML}
{_table_and_net_xml()}
{_CAMERAS_XML}
{_ball_xml(config)}
  </worldbody>
{_contacts_xml(config)}
</mujoco>
"""


def build_spec(config: WorldConfig | None = None, robot: RobotSpec | None = None) -> mujoco.MjSpec:
    """The world's `MjSpec`, with the arm attached when `robot` is given."""
    spec = mujoco.MjSpec.from_string(scene_xml(config or WorldConfig()))
    if robot is not None:
        from robots.mujoco_model import attach_arm

        attach_arm(spec, robot)
    return spec
