"""The MuJoCo world reproduces real ball behaviour with its default parameters."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from prediction import physics as ph
from prediction.coefficients import DEFAULT, PhysicsConfig
from prediction.table import BALL_RADIUS_M
from sim.ball import Ball
from sim.flight import fly
from sim.launcher import launch
from sim.referee import EventKind
from sim.world import World, build_world
from sim.world_config import WorldConfig, mean_restitution, sample_ball
from ttbot.errors import ConfigError


def drop_rebound(
    config: WorldConfig | None = None, drop_m: float = 0.305, world: World | None = None
) -> tuple[float, float]:
    """Drop the ball (bottom at `drop_m` above the table); return (rebound height [m], restitution)."""
    world = world or build_world(config)
    world.set_ball([0.6, 0.3, drop_m + BALL_RADIUS_M], np.zeros(3), np.zeros(3))
    v_in = v_out = None
    touching = was = False
    heights = []
    for _ in range(1200):
        v_before = world.ball_state().vel[2]
        world.step()
        touching = any(name == "table" for name, _ in world.ball_contacts())
        if touching and not was and v_in is None:
            v_in = v_before
        if was and not touching and v_out is None:
            v_out = world.ball_state().vel[2]
        was = touching
        if v_out is not None:
            heights.append(world.ball_state().pos[2] - BALL_RADIUS_M)
    assert v_in is not None and v_out is not None
    return max(heights), -v_out / v_in


def model_rebound(cfg: PhysicsConfig = DEFAULT, drop_m: float = 0.305) -> float:
    """The ball model's rebound height [m] for the same drop (1 ms RK4 steps, drag included)."""
    roll = ph.rollout(
        [0.6, 0.3, drop_m + BALL_RADIUS_M], np.zeros(3), np.zeros(3), duration_s=1.0,
        cfg=dataclasses.replace(cfg, dt_s=0.001),
    )  # fmt: skip
    after = roll.times > roll.bounce_t[0]
    return float(roll.pos[0, after, 2].max() - BALL_RADIUS_M)


def test_drop_test_rebounds_with_the_identified_restitution():
    """From 305 mm the ball rebounds with the identified ball's restitution (0.958 +- 0.015) to the
    model's rebound height (~260 mm) +- 10 mm.

    The recorded balls are livelier than the ITTF rule (a 305 mm drop rebounds to 230-260 mm, normal
    restitution ~0.87-0.93): the data's restitution, 0.958, lies above that range, and the world
    follows the data. The world bounces by the model (`WorldConfig.table_bounce`); the restitution
    measured from the velocities one step either side of the contact reads ~0.004 low (gravity).
    """
    height, restitution = drop_rebound()
    target_e, target_h = mean_restitution(DEFAULT), model_rebound()
    print(f"rebound {height * 1000:.1f} mm (model {target_h * 1000:.1f}), restitution {restitution:.3f}")
    assert abs(restitution - target_e) <= 0.015
    assert abs(height - target_h) <= 0.010


@pytest.mark.parametrize("e", [0.88, 0.92, 0.99])
def test_a_drawn_balls_restitution_reaches_the_contact(e):
    """set_ball_model with another restitution changes the world's bounce at run time: the drop test
    then rebounds with that restitution (within 0.01; the exact bounce uses `World.ball_model`)."""
    ball = dataclasses.replace(DEFAULT, restitution_speeds_mps=(1.0,), restitution_values=(e,))
    world = build_world()
    world.set_ball_model(ball)
    _, restitution = drop_rebound(world=world)
    print(f"target {e:.3f}: restitution {restitution:.3f}")
    assert abs(restitution - e) <= 0.01


def test_the_world_flies_the_ball_model():
    """Flown by the same equations, a spinning ball's path in MuJoCo stays within 6 mm of the model's
    over 0.6 s (MuJoCo's semi-implicit Euler at 1 ms), and its spin decays as the model's."""
    p0, v0, w0 = [1.5, 0.3, 1.3], [-12.0, 2.0, 0.5], [100.0, 200.0, -300.0]
    world = build_world()
    world.set_ball(p0, v0, w0)
    world.step(600)
    roll = ph.rollout(p0, v0, w0, duration_s=0.6, bounces=False)
    got = world.ball_state()
    assert np.linalg.norm(got.pos - roll.pos[0, -1]) < 0.006
    np.testing.assert_allclose(got.spin, roll.spin[0, -1], rtol=1e-3)


def test_first_bounce_agrees_with_the_model_for_amateur_balls():
    """For 40 seeded amateur launcher balls MuJoCo's first table bounce (the world's exact bounce, at
    the instant its bottom crosses the surface) lies a median of < 6 mm and at most 8 mm (1.5 ms) from
    the model's (`prediction.physics.first_bounce`): what is left is MuJoCo's semi-implicit Euler at
    1 ms against the model's RK4."""
    balls = launch("amateur", 40, seed=11)
    t, pos = ph.first_bounce(*(np.array([getattr(b, k) for b in balls]) for k in ("pos", "vel", "spin")))
    dist, dt = [], []
    for i, ball in enumerate(balls):
        f = fly(ball, duration_s=1.5, stop_at="first_bounce")
        assert np.isnan(f.first_bounce_t) == np.isnan(t[i])
        if not np.isnan(t[i]):
            dist.append(np.linalg.norm(pos[i] - f.first_bounce_pos))
            dt.append(abs(t[i] - f.first_bounce_t))
    print(f"{len(dist)} bounces: median {1000 * np.median(dist):.1f} mm, max {1000 * np.max(dist):.1f} mm")
    assert len(dist) >= 30
    assert np.median(dist) < 0.006 and np.max(dist) < 0.008 and np.max(dt) < 0.0015


def throw(
    spin: tuple[float, float, float], pos: tuple = (1.6, 0.0, 0.30), vel: tuple = (-7.0, 0.0, 1.2)
) -> tuple[float, np.ndarray, float]:
    """Throw the same ball with `spin`: (first bounce x [m], bounce pos [m], share of the speed along x
    kept by the bounce [-]); MuJoCo's bounce lies within 1 cm of the model's and its velocity along x
    after it within 0.3 m/s of the model's (the bounce is the model's; what is left is the air over
    the 10 ms the share is measured over and Euler against RK4)."""
    ball = Ball(pos=np.array(pos, float), vel=np.array(vel, float), spin=np.array(spin, float))
    flight = fly(ball, duration_s=0.8, sample_dt_s=0.001, stop_at="none")
    assert flight.events[0].kind == EventKind.BOUNCE_ROBOT
    i = int(np.searchsorted(flight.times, flight.first_bounce_t))
    kept = flight.vel[i + 8, 0] / flight.vel[i - 2, 0]  # share of the speed along x kept by the bounce
    roll = ph.rollout(ball.pos, ball.vel, ball.spin, duration_s=0.8)
    model_kept = roll.bounce_vel_out[0, 0] / roll.bounce_vel_in[0, 0]
    dist = np.linalg.norm(flight.first_bounce_pos - roll.bounce_pos[0])
    print(
        f"spin {spin}: bounce {dist * 1000:.1f} mm from the model's; kept {kept:.3f} (model {model_kept:.3f})"
    )
    assert dist < 0.01  # the world flies the model
    assert abs(kept - model_kept) * abs(roll.bounce_vel_in[0, 0]) < 0.3  # and bounces it
    return float(flight.first_bounce_pos[0]), flight.first_bounce_pos, float(kept)


PUSH = {"pos": (0.5, 0.0, 0.5), "vel": (-3.0, 0.0, 0.0)}
"""A slow, steep ball: without spin its contact point slips less than friction's Coulomb cap allows,
so that topspin and backspin change what the bounce does to it (a fast flat ball already slides at
the cap, like a backspin one)."""


def test_topspin_lands_shorter_and_kicks_forward():
    """A topspin ball lands shorter than the flat throw and leaves the table faster along the flight,
    in MuJoCo as in the model."""
    x_flat, _, k_flat = throw((0, 0, 0), **PUSH)
    x_top, _, k_top = throw((0, -300, 0), **PUSH)  # topspin for a ball flying toward -x
    print(f"topspin lands {100 * (x_top - x_flat):+.1f} cm shorter; keeps {k_top:.3f} vs {k_flat:.3f}")
    assert x_top > x_flat + 0.02  # shorter: the robot is at -x, so a shorter ball bounces at larger x
    assert k_top > 1.0 > k_flat  # kicks forward: leaves faster along the flight than it came


def test_backspin_floats_longer_and_checks():
    """A backspin ball lands longer than the flat throw and leaves the table slower along the flight,
    in MuJoCo as in the model."""
    x_flat, _, k_flat = throw((0, 0, 0), **PUSH)
    x_back, _, k_back = throw((0, 300, 0), **PUSH)
    print(f"backspin lands {100 * (x_flat - x_back):+.1f} cm longer; keeps {k_back:.3f} vs {k_flat:.3f}")
    assert x_back < x_flat - 0.02
    assert k_back < k_flat - 0.1  # checks: keeps less of its speed along the flight


def test_sidespin_curves():
    """Sidespin about +z curves a ball flying toward -x to -y (Magnus w x v), and the opposite spin to
    +y, in MuJoCo as in the model."""
    _, p_flat, _ = throw((0, 0, 0))
    _, p_left, _ = throw((0, 0, 300))
    _, p_right, _ = throw((0, 0, -300))
    print(
        f"sidespin curve {100 * (p_left[1] - p_flat[1]):+.1f} cm / {100 * (p_right[1] - p_flat[1]):+.1f} cm"
    )
    assert p_left[1] < p_flat[1] - 0.03
    assert p_right[1] > p_flat[1] + 0.03


@pytest.mark.parametrize("target", ["table", "net_low", "net_mid", "net_top"])
def test_no_tunnelling_at_25_mps(target):
    """A 25 m/s ball straight at the table or anywhere on the net is stopped by it, never passes through."""
    if target == "table":
        ball = Ball(pos=[0.5, 0.0, 0.5], vel=[0.0, 0.0, -25.0], spin=[0, 0, 0])
    else:
        z = {"net_low": 0.03, "net_mid": 0.08, "net_top": 0.14}[target]
        ball = Ball(pos=[0.5, 0.3, z], vel=[-25.0, 0.0, 0.0], spin=[0, 0, 0])
    flight = fly(ball, duration_s=0.1, sample_dt_s=0.001, stop_at="none")
    kinds = [e.kind for e in flight.events]
    if target == "table":
        assert kinds[0] == EventKind.BOUNCE_OPPONENT
        assert flight.pos[:, 2].min() > -0.03
    else:
        assert kinds[0] == EventKind.NET
        assert flight.pos[:, 0].min() > -0.03


def test_spin_is_reported_in_the_world_frame():
    """After the ball has turned, ball_state().spin is still the world-frame angular velocity (decayed
    by the model's k_w), and the lift the world applies uses it: qacc equals the model's acceleration."""
    world = build_world()
    world.set_ball([0.0, 0.0, 2.0], [1.0, -2.0, 0.5], [30.0, 40.0, 0.0])
    world.step(200)
    spin = world.ball_state().spin
    decay = np.exp(-DEFAULT.k_spin_decay * world.t)
    np.testing.assert_allclose(spin, np.array([30.0, 40.0, 0.0]) * decay, rtol=1e-6, atol=1e-9)
    world.apply_air()
    mujoco.mj_forward(world.model, world.data)
    vel = world.ball_state().vel
    qacc = world.data.qacc[world.ball_qvel_adr : world.ball_qvel_adr + 3]
    np.testing.assert_allclose(qacc, ph.acceleration(vel[None], spin[None])[0], rtol=1e-9, atol=1e-9)


def test_sample_ball_draws_the_models_spreads():
    """sample_ball: a log-normal lift factor of mean 1 and relative std `lift_spread`, a normal
    restitution shift of std `restitution_spread`, clipped to 0.5-1.5 and 0.8-0.99; reproducible."""
    narrow = dataclasses.replace(
        DEFAULT, restitution_values=(0.895,) * len(DEFAULT.restitution_values), restitution_spread=0.02,
        lift_spread=0.1,
    )  # fmt: skip
    for cfg in (narrow, DEFAULT):
        rng = np.random.default_rng(3)
        balls = [sample_ball(cfg, rng) for _ in range(4000)]
        lift = np.array([b.lift_slope / cfg.lift_slope for b in balls])
        np.testing.assert_allclose([b.lift_max / cfg.lift_max for b in balls], lift)
        e = np.array([b.restitution_values[0] for b in balls])
        assert lift.min() >= 0.5 and lift.max() <= 1.5 and e.min() >= 0.8 and e.max() <= 0.99
        if cfg is narrow:  # no clipping: the spreads themselves
            assert np.mean(lift) == pytest.approx(1.0, abs=0.01)
            assert np.std(lift) == pytest.approx(0.1, rel=0.05)
            assert np.std(e) == pytest.approx(0.02, rel=0.05)
        else:  # 0.958 + N(0, 0.065) clips at 0.99 above +0.5 sd
            assert np.mean(e >= 0.99) == pytest.approx(0.31, abs=0.03)
    a, b = sample_ball(DEFAULT, np.random.default_rng(5)), sample_ball(DEFAULT, np.random.default_rng(5))
    assert a == b and a.lift_spread == 0 and a.restitution_spread == 0


def test_set_ball_model_moves_the_table_contact_and_the_trials_flag_is_off():
    """A drawn ball's restitution sets the ball-table pair's damping through the tuned map; trials
    fly the mean ball unless TrialConfig.ball_spread."""
    from sim.trial import TrialConfig

    world = build_world()
    cfg = world.config
    assert world.model.pair_solref[world.table_pair][1] == pytest.approx(-cfg.table_damping())
    lively = dataclasses.replace(DEFAULT, restitution_values=(0.99,) * len(DEFAULT.restitution_values))
    world.set_ball_model(lively)
    assert world.model.pair_solref[world.table_pair][1] == pytest.approx(-cfg.ball_table_damping_map[-1][1])
    assert world.ball_model is lively
    assert TrialConfig().ball_spread is False


def test_compiles_without_arm_and_names_its_geoms():
    """The world compiles without an arm and has the table, net, floor and ball."""
    world = build_world()
    names = {world.geom_name(i) for i in range(world.model.ngeom)}
    assert {"table", "net", "floor", "ball"} <= names


def test_bad_config_is_rejected():
    """A negative timestep or a damping map out of order is rejected with a message naming the field."""
    with pytest.raises(ConfigError, match="timestep_s"):
        WorldConfig(timestep_s=-0.001)
    with pytest.raises(ConfigError, match="ball_table_damping_map"):
        WorldConfig(ball_table_damping_map=((0.95, 20.0), (0.90, 50.0)))


def test_the_tuned_contact_bounces_like_the_model():
    """Over sim.contact_fit's impact grid (no gravity, no air) MuJoCo's table bounce with the default
    contact (the fallback of the exact bounce, or all bounces with table_bounce "contact") agrees
    with `prediction.physics.bounce` as WorldConfig's docstring says: median errors below 0.03 in
    restitution, 0.08 m/s in tangential velocity and 6 rad/s in spin."""
    from sim.contact_fit import ContactParams, bounce_world, compare

    match, _ = compare(bounce_world(), ContactParams.of(WorldConfig()))
    print(match.line())
    assert match.restitution_median < 0.03
    assert match.tangential_median < 0.08
    assert match.spin_median < 6.0


@pytest.mark.parametrize("distribution", ["amateur", "topspin", "backspin"])
def test_the_world_bounces_like_the_model_on_balls_of_play(distribution):
    """On launcher balls the velocity 4 ms after the first table bounce equals the ball model's
    (`physics.rollout` from the world's state 3 ms before it) to a median of < 0.01 m/s and at most
    0.02 m/s: the bounce is exact; MuJoCo's contact alone was off by a median of 0.15-0.34 m/s."""
    cfg = dataclasses.replace(DEFAULT, dt_s=0.001)
    errors = []
    for ball in launch(distribution, 12, seed=0):
        f = fly(ball, duration_s=1.0, sample_dt_s=0.001, stop_at="none")
        if np.isnan(f.first_bounce_t):
            continue
        i = int(np.searchsorted(f.times, f.first_bounce_t))
        j0, j1 = i - 3, i + 4
        roll = ph.rollout(f.pos[j0], f.vel[j0], f.spin[j0], duration_s=0.0075, cfg=cfg)
        k = int(np.argmin(np.abs(roll.times - (f.times[j1] - f.times[j0]))))
        errors.append(np.linalg.norm(f.vel[j1] - roll.vel[0, k]))
    print(
        f"{distribution}: {len(errors)} bounces, median {np.median(errors):.4f} m/s, max {np.max(errors):.4f}"
    )
    assert len(errors) >= 8
    assert np.median(errors) < 0.01 and np.max(errors) < 0.02


def test_contact_bounce_is_still_available():
    """table_bounce "contact" leaves the bounce to MuJoCo's contact: a drop still rebounds near the
    model's restitution (the drop does not slide, where the tuned contact matches best)."""
    _, restitution = drop_rebound(WorldConfig(table_bounce="contact"))
    assert abs(restitution - mean_restitution(DEFAULT)) <= 0.015
    with pytest.raises(ConfigError, match="table_bounce"):
        WorldConfig(table_bounce="exact")


def test_a_ball_mujoco_cannot_fly_has_no_bounce(tmp_path, monkeypatch):
    """At 1e10 m/s MuJoCo's acceleration diverges and it resets the world: the flight says so and stops,
    `sim fly`'s record has no bounce but a reason, and the next ball flies normally again."""
    from sim.flight import first_bounce_record

    monkeypatch.chdir(tmp_path)  # MuJoCo logs its warning to MUJOCO_LOG.TXT in the working folder

    wild = Ball(pos=[1.5, 0.0, 0.3], vel=[-1e10, 0.0, 1.0], spin=[0.0, 0.0, 0.0])
    flight = fly(wild, stop_at="first_bounce")
    assert flight.diverged and np.isnan(flight.first_bounce_t) and len(flight.times) == 1
    record = first_bounce_record(wild)
    assert record["bounce_t"] is None and "MuJoCo cannot fly" in record["reason"]
    tame = fly(Ball(pos=[1.5, 0.0, 0.3], vel=[-7.0, 0.0, 1.0], spin=[0.0, 0.0, 0.0]), stop_at="first_bounce")
    assert not tame.diverged and tame.first_bounce_pos[0] < 0
