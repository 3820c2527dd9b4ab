"""Tests of sim.dataset: randomised MuJoCo flights and the perception noise model."""

from __future__ import annotations

import numpy as np
import pytest

from sim.dataset import (
    DatasetConfig,
    NoiseConfig,
    RandomisationConfig,
    generate,
    generate_cached,
    observe,
)
from sim.world_config import WorldConfig
from ttbot.errors import ConfigError


def test_noise_model_statistics():
    """Over 20 000 points: ~2 mm noise per axis, ~2 % drop-outs, ~0.5 % outliers of ~0.1 m, some swaps."""
    rng = np.random.default_rng(0)
    n = 20_000
    times = np.arange(n) * 0.005
    pos = np.zeros((n, 3))
    cfg = NoiseConfig()
    t, xyz, out = observe(times, pos, cfg, rng)
    assert 1 - len(t) / n == pytest.approx(cfg.dropout, abs=0.005)
    assert out.mean() == pytest.approx(cfg.outlier_rate, abs=0.0015)
    assert xyz[~out].std(axis=0) == pytest.approx([cfg.std_m] * 3, rel=0.05)
    assert np.median(np.abs(xyz[out]).max(axis=1)) > 0.05
    swaps = np.sum(np.diff(t) < 0)
    assert 0.5 * cfg.swap_rate * len(t) < swaps < 1.5 * cfg.swap_rate * len(t)


def test_generation_is_deterministic_and_observes_the_truth():
    """The same seed gives the same flights; inlier observations lie within 1 cm of the true centres."""
    a = generate(DatasetConfig(n=3, seed=9))
    b = generate(DatasetConfig(n=3, seed=9))
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.obs_xyz, y.obs_xyz)
        np.testing.assert_array_equal(x.pos, y.pos)
        inl = ~x.outlier
        true = np.array([x.true_pos(t) for t in x.obs_t[inl]])
        assert np.abs(x.obs_xyz[inl] - true).max() < 0.01
        assert np.isfinite(x.bounce_t) and x.bounce_pos[0] < 0


def test_worlds_are_randomised_in_groups():
    """Flights in one group share a drawn ball; the next group's differs; None keeps the defaults."""
    trajs = generate(DatasetConfig(n=4, seed=1, randomise=RandomisationConfig(group=2)))
    assert trajs[0].world == trajs[1].world != trajs[2].world
    plain = generate(DatasetConfig(n=1, seed=1, randomise=None))[0]
    default = WorldConfig()
    assert plain.world["table_solref"] == list(default.table_solref())
    assert plain.world["drag_coefficient"] == default.ball.drag_coefficient


def test_randomisation_draws_around_the_ball_model():
    """Drawn balls: drag within +-10 %, friction within +-20 %, lift and restitution from the model's
    spreads (they vary), and the contact follows the drawn restitution and friction."""
    base = WorldConfig()
    rng = np.random.default_rng(0)
    worlds = [RandomisationConfig().draw(rng) for _ in range(200)]
    drag = np.array([w.ball.drag_coefficient for w in worlds]) / base.ball.drag_coefficient
    fric = np.array([w.ball.friction for w in worlds]) / base.ball.friction
    lift = np.array([w.ball.lift_slope for w in worlds]) / base.ball.lift_slope
    damping = np.array([w.table_damping() for w in worlds])
    assert 0.9 <= drag.min() and drag.max() <= 1.1 and 0.8 <= fric.min() and fric.max() <= 1.2
    assert np.std(lift) > 0.2 and np.ptp(damping) > 20.0
    fixed = RandomisationConfig(spread=False).draw(rng)
    assert fixed.ball.lift_slope == base.ball.lift_slope


def test_hitting_plane_crossing_is_on_the_trajectory():
    """hit_pos lies on the plane x = hit_plane_x_m and on the true trajectory at hit_t."""
    for tr in generate(DatasetConfig(n=4, seed=2)):
        if np.isnan(tr.hit_t):
            continue
        assert tr.hit_pos[0] == pytest.approx(-1.6, abs=1e-9)
        np.testing.assert_allclose(tr.true_pos(tr.hit_t), tr.hit_pos, atol=2e-3)


def test_cache_round_trip(tmp_path):
    """A cached dataset reloads with identical arrays and records."""
    cfg = DatasetConfig(n=2, seed=4)
    a = generate_cached(cfg, tmp_path)
    b = generate_cached(cfg, tmp_path)
    assert len(list(tmp_path.glob("*.npz"))) == 1
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.obs_t, y.obs_t)
        assert x.world == y.world and x.hit_t == y.hit_t


def test_configs_validate():
    """Bad noise and randomisation parameters raise ConfigError naming the field."""
    with pytest.raises(ConfigError, match="dropout"):
        NoiseConfig(dropout=0.9)
    with pytest.raises(ConfigError, match="friction_scale"):
        RandomisationConfig(friction_scale=(1.2, 0.8))
