"""Tests of prediction.predictor and prediction.evaluate on MuJoCo flights."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
import torch

from prediction import evaluate, lstm
from prediction.physics import PhysicsConfig
from prediction.predictor import (
    DEFAULT_WEIGHTS,
    Predictor,
    PredictorConfig,
    card,
    load_networks,
    physics_track,
)
from prediction.types import BallPrediction
from sim.dataset import DatasetConfig, RandomisationConfig, generate
from ttbot.errors import ConfigError


@pytest.fixture(scope="module")
def flights():
    # drag and friction drawn, lift and restitution the model's: the physics model is held to 20 ms here
    return generate(DatasetConfig(n=6, seed=901, randomise=RandomisationConfig(spread=False)))


def _hittable(flights: list) -> list:
    """The flights that cross the hitting plane above the table's height (others drop past its end)."""
    out = [tr for tr in flights if np.isfinite(tr.hit_t) and tr.hit_pos[2] > 0.0]
    assert out, "no flight of the fixture crosses the hitting plane above the table"
    return out


def _zero_networks() -> lstm.DualLSTM:
    """Networks whose every correction is zero (head weights, bias and output mean zero)."""
    model = lstm.DualLSTM()
    with torch.no_grad():
        for net in (model.flight, model.bounce, model.pure):
            net.head.weight.zero_()
            net.head.bias.zero_()
    model.eval()
    return model


def _stream(pred: Predictor, traj, until: float) -> BallPrediction | None:
    out = None
    for i, (t, z) in enumerate(zip(traj.obs_t, traj.obs_xyz, strict=True)):
        if t > until:
            break
        out = pred.update(float(t), i, z) or out
    return out


def test_physics_prediction_crosses_the_hitting_plane_near_the_truth(flights):
    """200 ms before the ball reaches x = -1.6 m the physics prediction's crossing lies within 8 cm and
    20 ms of the true one, and the message's arrays are consistent (the worlds draw the table friction
    +-20 %, and the identified bounce slides at its Coulomb cap: a prediction made through the bounce
    misses by up to ~7 cm)."""
    for tr in _hittable(flights):
        pred = Predictor(PredictorConfig(mode="physics"))
        p = _stream(pred, tr, tr.hit_t - 0.2)
        assert p is not None and p.model == "physics" and p.version == "physics-1"
        assert abs(p.crossing_t - tr.hit_t) < 0.02
        assert np.linalg.norm(p.crossing_pos - tr.hit_pos) < 0.08
        assert p.samples.shape == p.sample_vel.shape == (len(p.times), 3)
        assert p.cov.shape == (9, 9) and np.all(np.isfinite(p.samples))
        assert not p.samples.flags.writeable


def test_hybrid_with_networks_off_is_the_physics_model(flights):
    """With every correction zero the hybrid prediction is the physics one, before and after the bounce."""
    tr = _hittable(flights)[0]
    zero = _zero_networks()
    for until in (tr.bounce_t - 0.05, tr.hit_t - 0.05):
        a = Predictor(PredictorConfig(mode="physics"))
        b = Predictor(PredictorConfig(mode="hybrid"), networks=zero)
        pa, pb = _stream(a, tr, until), _stream(b, tr, until)
        np.testing.assert_allclose(b.track().at(tr.hit_t), a.track().at(tr.hit_t), atol=1e-12)
        np.testing.assert_allclose([pb.bounce_t, pb.crossing_t], [pa.bounce_t, pa.crossing_t], atol=1e-12)
        np.testing.assert_array_equal(pb.samples, pa.samples)
        assert pb.model == "hybrid"


def test_after_the_bounce_the_hybrid_flies_the_physics_model_unless_asked(flights):
    """The shipped networks correct the flight up to the bounce; after it the hybrid is the physics
    prediction, and with `correct_after_bounce` the flight network corrects it there too."""
    tr = _hittable(flights)[0]
    nets, _ = load_networks()
    runs = {}
    for key, cfg in (
        ("physics", PredictorConfig(mode="physics")),
        ("hybrid", PredictorConfig(mode="hybrid")),
        ("after", PredictorConfig(mode="hybrid", correct_after_bounce=True)),
    ):
        pred = Predictor(cfg, networks=nets if key != "physics" else None)
        before = _stream(pred, tr, tr.bounce_t - 0.03)
        assert before is not None and not pred.estimator.bounced
        runs[key] = (before, _stream(pred, tr, tr.hit_t - 0.05))
        assert pred.estimator.bounced
    (pb, pa), (hb, ha), (ab, aa) = runs["physics"], runs["hybrid"], runs["after"]

    def moved(a: BallPrediction, b: BallPrediction) -> float:  # largest difference of common samples [m]
        k = min(len(a.times), len(b.times))
        return float(np.abs(a.samples[:k] - b.samples[:k]).max())

    assert moved(hb, pb) > 1e-4  # corrected before the bounce
    np.testing.assert_array_equal(ha.samples, pa.samples)  # not after it
    np.testing.assert_array_equal(ab.samples, hb.samples)  # the option changes nothing before it
    assert moved(aa, pa) > 1e-4  # and corrects after it


def test_reset_forgets_the_track(flights):
    """After reset() the predictor has no prediction until a new track starts."""
    pred = Predictor(PredictorConfig(mode="physics"))
    _stream(pred, flights[1], 0.2)
    pred.reset()
    assert pred.predict() is None


def test_shipped_weights_load_with_their_card():
    """The shipped weights load (weights_only) and their card records how to reproduce them."""
    model, version = load_networks()
    assert version.startswith("dual-lstm-")
    c = card(DEFAULT_WEIGHTS)
    assert c["command"].startswith("ttbot train") and c["data"]["train_seed"] != c["data"]["val_seed"]
    assert set(c["val_median_error_mm"]) == {"physics", "lstm", "hybrid"}
    json.dumps(c)


def test_evaluate_scores_every_mode_at_every_lead(flights):
    """errors() gives one error per scored flight per mode and lead; summary() their medians in mm."""
    model, _ = load_networks()
    errs = evaluate.errors(flights, model)
    n = sum(1 for tr in flights if np.isfinite(tr.hit_t))
    for mode in ("physics", "lstm", "hybrid"):
        for lead in evaluate.LEADS_MS:
            assert 0 < len(errs[mode][lead]) <= n
    s = evaluate.summary(errs)
    assert s["physics"]["100"] <= s["physics"]["300"]


def test_config_validates():
    """Unknown modes and hitting planes off the robot's side raise ConfigError."""
    with pytest.raises(ConfigError, match="mode"):
        PredictorConfig(mode="oracle")
    with pytest.raises(ConfigError, match="hit_plane_x_m"):
        PredictorConfig(hit_plane_x_m=1.0)
    with pytest.raises(ConfigError, match="no such weights"):
        load_networks("/nonexistent/weights.pt")


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (lambda: np.random.default_rng(0).bytes(1000), "not a weights file torch can read"),
        (lambda: b"", "empty"),
        (lambda: torch.zeros(3), "holds a Tensor, not a state dict"),
        (lambda: {"flight.head.weight": torch.zeros(3)}, "not a dual-LSTM state dict of this shape"),
    ],
    ids=["random bytes", "empty", "bare tensor", "other state dict"],
)
def test_bad_weights_files_are_one_line_config_errors(tmp_path, content, message):
    """A weights file of random bytes, an empty one, a bare tensor or another network's state dict
    raises ConfigError naming the file in one line."""
    path = tmp_path / "w.pt"
    data = content()
    if isinstance(data, bytes):
        path.write_bytes(data)
    else:
        torch.save(data, path)
    with pytest.raises(ConfigError, match=message) as exc:
        load_networks(path)
    assert str(exc.value).startswith(str(path)) and "\n" not in str(exc.value)


def test_track_interpolation_matches_a_dense_rollout(flights):
    """20 ms samples, Hermite-interpolated, match a 1 ms rollout to 0.05 mm, the bounce included."""
    pred = Predictor(PredictorConfig(mode="physics"))
    tr = flights[2]
    _stream(pred, tr, tr.bounce_t - 0.1)
    est = pred.estimator.estimate()
    coarse = physics_track(est, 0.5, PhysicsConfig(dt_s=0.02))
    fine = physics_track(est, 0.5, PhysicsConfig(dt_s=0.001))
    for t in est.t + np.linspace(0.0, 0.45, 91):
        assert np.linalg.norm(coarse.at(t) - fine.at(t)) < 5e-5


@pytest.mark.parametrize("mode", ["physics", "hybrid"])
def test_a_serve_is_predicted_through_its_own_bounce_to_the_robots_half(mode):
    """A serve (from behind the far end line, down onto the server's half first) flown by the predictor's
    own model, observed every 5 ms: from the first predictions on, the prediction's bounce is the one on
    the robot's half (within 10 ms and 10 cm of the model's, 3 ms and 4 cm just before the serve's own
    bounce: the spin is barely seen), the server's bounce flown through, and so it stays after that
    bounce until the ball bounces on the robot's half (hybrid with networks that correct nothing takes
    the same paths)."""
    from prediction.physics import rollout

    pred = Predictor(PredictorConfig(mode=mode), networks=_zero_networks() if mode == "hybrid" else None)
    phys = replace(pred.config.estimator.physics, dt_s=0.001)
    r = rollout(
        [1.9, 0.0, 0.23], [-7.3, 0.0, -1.2], [0.0, -20.0, 60.0], duration_s=0.8, cfg=phys, max_bounces=2
    )
    after = rollout(r.bounce_pos[0], r.bounce_vel_out[0], r.bounce_spin_out[0], duration_s=0.8, cfg=phys)
    serve_t, robot_t = float(r.bounce_t[0]), float(r.bounce_t[0] + after.bounce_t[0])
    assert r.bounce_pos[0, 0] > 0 > after.bounce_pos[0, 0]
    seen, between = [], []
    for i, t in enumerate(np.arange(0.0, 0.75, 0.005)):
        p = pred.update(float(t), i, np.array([np.interp(t, r.times, r.pos[0, :, k]) for k in range(3)]))
        if p is not None and t < serve_t:
            seen.append((p.bounce_t, p.bounce_pos))
        elif p is not None and serve_t + 0.02 < t < robot_t - 0.02:
            between.append((p.bounce_t, p.bounce_pos))
    assert len(seen) >= 10 and len(between) >= 10
    for bt, bp in between:
        assert abs(bt - robot_t) < 0.003 and np.linalg.norm(bp[:2] - after.bounce_pos[0, :2]) < 0.04
    errs = np.array(
        [(abs(bt - robot_t), np.linalg.norm(bp[:2] - after.bounce_pos[0, :2])) for bt, bp in seen]
    )
    assert all(bp[0] < 0 for _, bp in seen)
    assert errs[:, 0].max() < 0.01 and errs[:, 1].max() < 0.1  # the first predictions know little spin
    assert errs[-1, 0] < 0.003 and errs[-1, 1] < 0.04
