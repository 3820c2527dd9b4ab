"""Tests of prediction.physics: flight and bounce model, rollouts, and agreement with the MuJoCo world."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np
import pytest

from prediction import physics as ph
from prediction.table import BALL_RADIUS_M, HALF_LENGTH_M
from sim.flight import fly
from sim.launcher import launch
from sim.world import build_world
from ttbot.errors import ConfigError, PredictionError

NO_AIR = ph.PhysicsConfig(drag_coefficient=0.0, lift_slope=0.0, air_viscosity_pas=0.0, spin_decay_per_s=0.0)


def _energy(roll: ph.Rollout, cfg: ph.PhysicsConfig) -> np.ndarray:
    """Mechanical energy per unit mass [J/kg] along a rollout (translation + rotation)."""
    v2 = np.sum(roll.vel**2, axis=-1)
    w2 = np.sum(roll.spin**2, axis=-1)
    return (
        0.5 * v2 + cfg.gravity_mps2 * roll.pos[..., 2] + 0.5 * cfg.ball_inertia_kgm2 / cfg.ball_mass_kg * w2
    )


def test_the_worlds_applied_aerodynamics_is_the_models_acceleration():
    """The MuJoCo world applies the flight ODE's acceleration: at random velocities and spins (the ball
    turned to a random orientation, so that its body-frame angular velocity differs from the spin),
    mj_forward's qacc equals `acceleration` (gravity included) and the angular qacc is -k_w w."""
    world = build_world()
    rng = np.random.default_rng(0)
    qp, qv = world.ball_qpos_adr, world.ball_qvel_adr
    for _ in range(20):
        v, w = rng.normal(size=3) * 6, rng.normal(size=3) * 250
        world.set_ball([0.0, 0.0, 1.0], v, np.zeros(3))
        quat = rng.normal(size=4)
        world.data.qpos[qp + 3 : qp + 7] = quat / np.linalg.norm(quat)
        rot = np.empty(9)
        mujoco.mju_quat2Mat(rot, world.data.qpos[qp + 3 : qp + 7])
        world.data.qvel[qv + 3 : qv + 6] = rot.reshape(3, 3).T @ w  # body frame
        world.apply_air()
        mujoco.mj_forward(world.model, world.data)
        np.testing.assert_allclose(world.ball_state().spin, w, rtol=1e-12, atol=1e-9)
        qacc = world.data.qacc[qv : qv + 3]
        ours = ph.acceleration(v[None], w[None])[0]
        np.testing.assert_allclose(qacc, ours, rtol=1e-9, atol=1e-9)
        spin_acc = rot.reshape(3, 3) @ world.data.qacc[qv + 3 : qv + 6]
        np.testing.assert_allclose(spin_acc, -ph.DEFAULT.k_spin_decay * w, rtol=1e-9, atol=1e-9)


def test_energy_is_conserved_without_air_and_lost_with_drag():
    """In vacuum RK4 conserves energy to 1e-9 J/kg; with drag the energy only decreases."""
    p, v, w = [0.0, 0.0, 1.5], [3.0, 1.0, 2.0], [10.0, -50.0, 5.0]
    far = [5.0, 5.0, 1.5]  # away from the table: no bounce
    roll = ph.rollout(np.add(p, far), v, w, duration_s=0.5, cfg=NO_AIR)
    e = _energy(roll, NO_AIR)[0]
    assert np.ptp(e) < 1e-9
    roll = ph.rollout(np.add(p, far), v, w, duration_s=0.5)
    e = _energy(roll, ph.DEFAULT)[0]
    assert np.all(np.diff(e) < 0)


def test_bounce_loses_energy_and_keeps_angular_momentum_about_the_contact():
    """A bounce never adds energy; friction acts at the contact point, so I w + m r (e_z x v) is conserved."""
    rng = np.random.default_rng(1)
    v = rng.normal(size=(200, 3)) * 4
    v[:, 2] = -np.abs(v[:, 2]) - 0.5
    w = rng.normal(size=(200, 3)) * 150
    c = replace(
        ph.DEFAULT, bounce_spin_coupling=1.0
    )  # a rigid ball (the identified one keeps less spin change)
    v2, w2 = ph.bounce(v, w, c)
    k_in = 0.5 * c.ball_mass_kg * np.sum(v**2, 1) + 0.5 * c.ball_inertia_kgm2 * np.sum(w**2, 1)
    k_out = 0.5 * c.ball_mass_kg * np.sum(v2**2, 1) + 0.5 * c.ball_inertia_kgm2 * np.sum(w2**2, 1)
    assert np.all(k_out <= k_in + 1e-12)
    ez = np.array([[0.0, 0.0, 1.0]])
    lin = c.ball_inertia_kgm2 * w + c.ball_mass_kg * c.ball_radius_m * ph.cross(ez, v)
    lout = c.ball_inertia_kgm2 * w2 + c.ball_mass_kg * c.ball_radius_m * ph.cross(ez, v2)
    np.testing.assert_allclose(lout[:, :2], lin[:, :2], atol=1e-12)
    assert np.all(v2[:, 2] > 0)


def test_vertical_drop_without_spin_rebounds_straight():
    """A spin-free vertical drop comes back vertical with v_z' = e v_z and no spin."""
    v2, w2 = ph.bounce(np.array([[0.0, 0.0, -3.0]]), np.zeros((1, 3)))
    assert v2[0, 0] == 0 and v2[0, 1] == 0 and np.all(w2 == 0)
    assert v2[0, 2] == pytest.approx(3.0 * float(ph.restitution(np.array(3.0))))


def test_mirror_symmetry_in_y():
    """Mirroring the state in y (spin is a pseudovector: w -> (-wx, wy, -wz)) mirrors the whole rollout."""
    p, v, w = np.array([1.5, 0.2, 0.3]), np.array([-5.0, -0.8, 1.5]), np.array([20.0, -80.0, 40.0])
    m = np.array([1.0, -1.0, 1.0])
    a = ph.rollout(p, v, w, duration_s=0.8)
    b = ph.rollout(p * m, v * m, w * np.array([-1.0, 1.0, -1.0]), duration_s=0.8)
    np.testing.assert_allclose(b.pos[0], a.pos[0] * m, atol=1e-12)
    assert b.bounce_t[0] == pytest.approx(a.bounce_t[0], abs=1e-12)


def test_spin_signs():
    """Topspin (w_y < 0 toward -x) dives and lands shorter, backspin floats, sidespin w_z > 0 curves to -y."""
    p, v = [1.5, 0.0, 0.3], [-5.0, 0.0, 0.8]
    t_none, b_none = ph.first_bounce(p, v, [0, 0, 0])
    t_top, b_top = ph.first_bounce(p, v, [0, -150, 0])
    t_back, b_back = ph.first_bounce(p, v, [0, 150, 0])
    assert b_top[0, 0] > b_none[0, 0] > b_back[0, 0]  # moving to -x: shorter means larger x
    assert t_top[0] < t_none[0] < t_back[0]
    _, b_side = ph.first_bounce(p, v, [0, 0, 150])
    assert b_side[0, 1] < -0.01
    # on the rebound topspin keeps the ball's speed, backspin brakes it
    vin = np.array([[-4.0, 0.0, -3.0]])
    top, _ = ph.bounce(vin, np.array([[0.0, -150.0, 0.0]]))
    back, _ = ph.bounce(vin, np.array([[0.0, 150.0, 0.0]]))
    assert top[0, 0] < back[0, 0] < 0


def test_batch_and_single_ball_paths_agree():
    """The plain-float path for one ball gives the numpy batch path's rollout to 1e-9."""
    balls = launch("amateur", 12, seed=3)
    p = np.array([b.pos for b in balls])
    v = np.array([b.vel for b in balls])
    w = np.array([b.spin for b in balls])
    batch = ph.rollout(p, v, w, duration_s=1.0)
    for i in range(len(balls)):
        one = ph.rollout(p[i], v[i], w[i], duration_s=1.0)
        np.testing.assert_allclose(one.pos[0], batch.pos[i], atol=1e-9)
        np.testing.assert_allclose(one.bounce_t, batch.bounce_t[i : i + 1], atol=1e-12)


def test_first_bounce_matches_the_mujoco_world():
    """For launcher balls the model's first bounce lies within 8 mm and 2 ms of the MuJoCo world's."""
    balls = launch("amateur", 25, seed=11)
    p = np.array([b.pos for b in balls])
    v = np.array([b.vel for b in balls])
    w = np.array([b.spin for b in balls])
    t, pos = ph.first_bounce(p, v, w)
    compared = 0
    for i, ball in enumerate(balls):
        f = fly(ball, duration_s=1.5, stop_at="first_bounce")
        if np.isnan(f.first_bounce_t) or abs(f.first_bounce_pos[0]) > HALF_LENGTH_M - 0.02:
            continue
        compared += 1
        assert abs(t[i] - f.first_bounce_t) < 0.002
        assert np.linalg.norm(pos[i] - f.first_bounce_pos) < 0.008
    assert compared >= 15


def test_rollout_command_matches_sim_fly_line_by_line(tmp_path: Path):
    """`ttbot rollout --json` and `ttbot sim fly --json` print the same contract for each ball, in order,
    with bounces within 8 mm and 2 ms."""
    balls = launch("amateur", 6, seed=21)
    lines = [
        json.dumps({"pos": b.pos.tolist(), "vel": b.vel.tolist(), "spin": b.spin.tolist()}) for b in balls
    ]
    lines.append(
        json.dumps({"pos": [1.5, 0.0, 0.3], "vel": [-8.0, 3.0, 1.0], "spin": [0, 0, 0]})
    )  # off the side
    f = tmp_path / "balls.jsonl"
    f.write_text("\n".join(lines) + "\n")

    def run(*cmd: str) -> list[dict]:
        out = subprocess.run(
            [sys.executable, "-m", "ttbot.cli", *cmd], capture_output=True, text=True, check=True
        )
        return [json.loads(x) for x in out.stdout.splitlines()]

    ours, sim = run("rollout", "--balls", str(f), "--json"), run("sim", "fly", "--balls", str(f), "--json")
    assert len(ours) == len(sim) == len(lines)
    for a, b in zip(ours, sim, strict=True):
        assert (a["bounce_t"] is None) == (b["bounce_t"] is None)
        if a["bounce_t"] is None:
            assert isinstance(a["reason"], str) and a["reason"]
            continue
        assert abs(a["bounce_t"] - b["bounce_t"]) < 0.002
        assert np.linalg.norm(np.subtract(a["bounce_pos"], b["bounce_pos"])) < 0.008


def test_fly_until_table_lands_a_return_on_the_opponents_half():
    """An outgoing ball from behind the robot's end comes down on the far half at the surface height."""
    cross = ph.fly_until_table([[-1.6, 0.0, 0.25]], [[6.0, 0.2, 1.5]], [[0.0, 50.0, 0.0]])
    assert cross.on_table[0] and cross.pos[0, 0] > 0
    assert cross.pos[0, 2] == pytest.approx(BALL_RADIUS_M, abs=1e-6)
    roll = ph.rollout([-1.6, 0.0, 0.25], [6.0, 0.2, 1.5], [0.0, 50.0, 0.0], duration_s=1.5)
    assert cross.t[0] == pytest.approx(roll.bounce_t[0], abs=1e-5)
    # a ball hit too long passes the end line
    long = ph.fly_until_table([-1.6, 0.0, 0.25], [12.0, 0.0, 2.0], [0.0, 0.0, 0.0])
    assert not long.on_table[0]


def test_bad_input_raises_our_errors():
    """Non-finite or misshapen states and bad coefficients raise PredictionError / ConfigError."""
    with pytest.raises(PredictionError, match="finite"):
        ph.rollout([0, 0, np.nan], [1, 0, 0], [0, 0, 0], duration_s=0.1)
    with pytest.raises(PredictionError, match="shape"):
        ph.rollout([0, 0], [1, 0, 0], [0, 0, 0], duration_s=0.1)
    with pytest.raises(ConfigError, match="drag_coefficient"):
        ph.PhysicsConfig(drag_coefficient=-1.0)
    with pytest.raises(ConfigError, match="restitution_values"):
        ph.PhysicsConfig(restitution_values=(1.5,) * 7)
