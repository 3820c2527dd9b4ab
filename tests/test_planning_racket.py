"""Tests of planning.racket: the impact model, the mirror law and the aim's boundary problem."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planning.racket import RacketModel, aim, impact, racket_for
from prediction.physics import PhysicsConfig
from prediction.table import BALL_RADIUS_M, NET_HEIGHT_M
from ttbot.errors import ConfigError, PlanningError

# a vacuum: no drag, no Magnus, no spin decay, so the flight is the parabola of the closed form
VACUUM = PhysicsConfig(drag_coefficient=0.0, lift_slope=0.0, air_viscosity_pas=0.0)


def _parabola_landing(p: np.ndarray, v: np.ndarray, g: float = 9.81) -> tuple[np.ndarray, float]:
    """Where and when a ball from p with velocity v comes down to z = r, in a vacuum (closed form)."""
    a, b, c = -0.5 * g, v[2], p[2] - BALL_RADIUS_M
    t = (-b - math.sqrt(b * b - 4 * a * c)) / (2 * a)
    return p[:2] + v[:2] * t, t


def test_mirror_law_inverts_the_impact() -> None:
    """The racket state of the mirror law turns the incoming ball into the wanted outgoing velocity."""
    rng = np.random.default_rng(0)
    model = RacketModel()
    for _ in range(50):
        v_in = np.array([rng.uniform(-7, -2), rng.uniform(-1.5, 1.5), rng.uniform(-2, 2)])
        w_in = rng.uniform(-150, 150, 3)
        v_out = np.array([rng.uniform(3, 8), rng.uniform(-1.5, 1.5), rng.uniform(-0.5, 3)])
        n, v_r = racket_for(v_in, w_in, v_out, model)
        got, _ = impact(v_in, w_in, n, v_r, model)
        assert np.linalg.norm(n) == pytest.approx(1.0)
        assert np.allclose(got, v_out, atol=1e-6)
        assert np.linalg.norm(np.cross(n, v_r)) < 1e-9  # the racket moves along its normal


def test_frictionless_mirror_law_is_the_reflection() -> None:
    """Without friction the normal is the direction of the velocity change and the racket speed
    follows the restitution law (v_out . n = (1 + e) s - e v_in . n)."""
    model = RacketModel(tangential_gain=0.0, restitution=0.76)
    v_in, v_out = np.array([-5.0, 0.5, 1.0]), np.array([6.0, -0.3, 1.5])
    n, v_r = racket_for(v_in, np.zeros(3), v_out, model)
    assert np.allclose(n, (v_out - v_in) / np.linalg.norm(v_out - v_in))
    s = float(v_r @ n)
    assert float(v_out @ n) == pytest.approx((1 + 0.76) * s - 0.76 * float(v_in @ n))


def test_aim_sends_an_analytic_ball_to_its_target() -> None:
    """In a vacuum the racket state sends the ball (by the impact model, then the closed-form
    parabola) to the target, clearing the net by the margin."""
    model = RacketModel()
    rng = np.random.default_rng(1)
    for _ in range(10):
        pos = np.array([rng.uniform(-1.9, -1.4), rng.uniform(-0.5, 0.5), rng.uniform(0.1, 0.45)])
        v_in = np.array([rng.uniform(-6, -3), rng.uniform(-1, 1), rng.uniform(-1.5, 2.5)])
        w_in = rng.uniform(-80, 80, 3)
        target = np.array([rng.uniform(0.5, 1.1), rng.uniform(-0.5, 0.5)])
        rs = aim(pos, v_in, w_in, target, model, VACUUM)
        v_out, _ = impact(v_in, w_in, rs.normal, rs.velocity, model, VACUUM)
        landing, _ = _parabola_landing(pos, v_out)
        assert np.linalg.norm(landing - target) < 0.01
        t_net = -pos[0] / v_out[0]
        z_net = pos[2] + v_out[2] * t_net - 0.5 * 9.81 * t_net**2
        assert z_net - BALL_RADIUS_M - NET_HEIGHT_M >= model.net_margin_m - 0.01


def test_aim_with_drag_and_spin_lands_on_target() -> None:
    """Under the full physics (drag, Magnus) the solved return lands within the aim tolerance."""
    from prediction.physics import fly_until_table

    model = RacketModel()
    pos, v_in, w_in = np.array([-1.6, 0.2, 0.3]), np.array([-4.5, -0.4, 1.2]), np.array([0.0, -80.0, 20.0])
    target = np.array([0.9, -0.2])
    rs = aim(pos, v_in, w_in, target, model)
    v_out, w_out = impact(v_in, w_in, rs.normal, rs.velocity, model)
    land = fly_until_table(pos, v_out, w_out)
    assert np.linalg.norm(land.pos[0, :2] - target) < 0.01
    assert rs.net_clearance_m >= model.net_margin_m - 0.01


def test_aim_refuses_a_target_on_the_robots_half() -> None:
    """A target that is not across the net is refused with a reason."""
    with pytest.raises(PlanningError, match="either side of the net"):
        aim(np.array([-1.6, 0, 0.3]), np.array([-4.0, 0, 1]), np.zeros(3), np.array([-0.5, 0.0]))


def test_racket_model_validates() -> None:
    """A restitution outside [0, 1] is a configuration error naming the field."""
    with pytest.raises(ConfigError, match="restitution"):
        RacketModel(restitution=1.5)


@pytest.mark.parametrize("spin_radps, max_rel", [(0.0, 0.06), (500.0, 0.08)])
def test_impact_model_predicts_the_mujoco_racket(spin_radps: float, max_rel: float) -> None:
    """Balls shot obliquely, with spin (each component within +-100 rad/s, or a serve's: 250-500 rad/s
    about a random axis, `spin_radps`), at the blade of the MuJoCo arm held in its ready pose leave it
    as the impact model says: median tangential error below 0.1 m/s, median velocity error below
    `max_rel` (the MuJoCo contact's restitution scatters by +-0.05 per shot, a little more with much
    spin: 4 % of the normal speed at 500 rad/s)."""
    import mujoco

    import robots
    from robots.mujoco_model import BLADE_GEOM, RACKET_SITE, joint_addresses
    from sim.world import build_world

    spec = robots.load("kr6")
    world = build_world(robot=spec)
    model, data = world.model, world.data
    qadr, vadr, _ = joint_addresses(model, spec)
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, RACKET_SITE)
    rng = np.random.default_rng(1)
    rel, tang = [], []
    for _ in range(12):
        mujoco.mj_resetData(model, data)
        data.qpos[qadr] = spec.q_ready
        mujoco.mj_forward(model, data)
        rot = data.site_xmat[site].reshape(3, 3).copy()
        n = rot[:, 2]
        v = -rng.uniform(2, 8) * n + rot[:, 0] * rng.uniform(-2, 2) + rot[:, 1] * rng.uniform(-2, 2)
        w = rng.uniform(-100, 100, 3)
        if spin_radps:
            w = rng.normal(size=3)
            w *= rng.uniform(0.5, 1.0) * spin_radps / np.linalg.norm(w)
        world.set_ball(data.site_xpos[site] + 0.06 * n, v, w)
        before = None
        for _ in range(300):
            # hold the arm still (bias compensation and a stiff PD) while the ball hits it
            data.qfrc_applied[vadr] = (
                data.qfrc_bias[vadr] + 2000.0 * (spec.q_ready - data.qpos[qadr]) - 50.0 * data.qvel[vadr]
            )
            state = world.ball_state()
            world.step()
            touching = any(name == BLADE_GEOM for name, _ in world.ball_contacts())
            if touching and before is None:
                before = state
            elif before is not None and not touching:
                break
        assert before is not None
        v_out = world.ball_state().vel
        pred, _ = impact(before.vel, before.spin, n, np.zeros(3), RacketModel())
        err = pred - v_out
        rel.append(np.linalg.norm(err) / np.linalg.norm(v_out))
        tang.append(np.linalg.norm(err - (err @ n) * n))
    assert np.median(rel) < max_rel
    assert np.median(tang) < 0.1
