"""Tests of prediction.lstm and prediction.train: real (short) training runs on MuJoCo flights."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from prediction import lstm, train_loop
from prediction import train as tr
from prediction.estimator import EstimatorConfig
from sim.dataset import DatasetConfig, generate


@pytest.fixture(scope="module")
def examples():
    """Examples from 16 training and 6 validation flights (distinct seeds)."""
    est = EstimatorConfig()
    train = tr.extract(generate(DatasetConfig(n=16, seed=501)), est)
    val = tr.extract(generate(DatasetConfig(n=6, seed=502)), est)
    return train, val


def test_feature_shapes_and_padding():
    """A window shorter than the networks' is front-padded with its oldest observation (time and
    position); features have the documented widths."""
    t = np.arange(5) * 0.005  # 20 ms of observations: the window's first steps lie before them
    xyz = np.stack([1.0 - 5 * t, 0 * t, 0.2 + t], axis=1)
    state = np.concatenate([xyz[-1], [-5.0, 0.0, 1.0], [0.0, -50.0, 0.0]])
    f = lstm.flight_features(t, xyz, float(t[-1]), state, np.eye(9) * 1e-4, False)
    assert f.shape == (lstm.SEQ_LEN, lstm.FLIGHT_IN)
    before = int(np.sum(float(t[-1]) + (np.arange(lstm.SEQ_LEN) - lstm.SEQ_LEN + 1) * lstm.WINDOW_DT_S < 0))
    assert before == lstm.SEQ_LEN - 4  # 0.02 s back covers 4 steps of 1/150 s after t = 0
    np.testing.assert_allclose(f[:before, 0:4], np.repeat(f[before - 1 : before, 0:4], before, 0))
    np.testing.assert_allclose(f[before - 1, 3], -float(t[-1]))  # the oldest observation's time offset
    assert not lstm.window_ready(t, float(t[-1]))
    b = lstm.bounce_features(f, 0.2, np.array([-0.5, 0.1, 0.02]), np.array([-4.0, 0.0, 2.5]))
    assert b.shape == (lstm.SEQ_LEN, lstm.BOUNCE_IN)
    assert lstm.pure_features(t, xyz, float(t[-1])).shape == (lstm.SEQ_LEN, lstm.PURE_IN)


def test_the_window_reads_the_same_flight_alike_at_any_camera_rate():
    """50, 150 and 300 Hz observations of one flight give the networks the same window to within the
    chords' sag (< 1 mm), and each is ready once it spans the window: a network trained on one rate
    reads another rig's ball as it learned it."""

    def ball(t: np.ndarray) -> np.ndarray:  # a falling, curving ball [m]
        return np.stack([1.0 - 6.0 * t, 0.3 * t + 2.0 * t**2, 0.3 + 1.0 * t - 4.9 * t**2], axis=1)

    t_now = 0.2
    state = np.concatenate([ball(np.array([t_now]))[0], [-6.0, 1.1, -0.96], [0.0, -80.0, 0.0]])
    feats = []
    for hz in (50.0, 150.0, 300.0):
        t = np.arange(0.0, t_now + 1e-9, 1.0 / hz)
        assert lstm.window_ready(t, t_now)
        assert not lstm.window_ready(t[t > t_now - 0.08], t_now)  # 80 ms do not span the window
        feats.append(lstm.flight_features(t, ball(t), t_now, state, np.eye(9) * 1e-4, False))
    for f in feats[1:]:
        np.testing.assert_allclose(f[:, 0:3], feats[0][:, 0:3], atol=1e-3)
        np.testing.assert_allclose(f[:, 3:], feats[0][:, 3:], atol=1e-12)
    offsets = (np.arange(lstm.SEQ_LEN) - lstm.SEQ_LEN + 1) * lstm.WINDOW_DT_S
    np.testing.assert_allclose(feats[0][:, 3], offsets)


def test_examples_have_finite_targets(examples):
    """Every flight example has finite inputs and targets; bounce examples are before the filter's bounce."""
    train, _ = examples
    assert len(train) > 300 and len(train.bounce_idx) > 100
    for a in (train.flight_x, train.flight_y, train.pure_x, train.pure_y):
        assert np.all(np.isfinite(a))
    assert np.all(train.flight_x[train.bounce_idx, 0, -1] == 0.0)  # the "bounced" flag is off


def test_short_training_lowers_the_validation_loss(examples):
    """300 real Adam steps lower the flight and ablation networks' held-out loss."""
    train, val = examples
    cfg = tr.TrainConfig(steps=300, seed=0)
    model = lstm.DualLSTM()
    for net, x, y, xv, yv in (
        (model.flight, train.flight_x, train.flight_y, val.flight_x, val.flight_y),
        (model.pure, train.pure_x, train.pure_y, val.pure_x, val.pure_y),
    ):
        m = train_loop.fit(net, x, y, xv, yv, cfg, "net")
        assert m["val_loss_final"] < m["val_loss_initial"]


def test_bounce_examples_target_the_true_bounce(examples):
    """With zero flight corrections the bounce targets are true minus physics bounce: small and finite."""
    train, _ = examples
    bx, by = tr.bounce_examples(train, np.zeros_like(train.flight_y), EstimatorConfig().physics, 0.8)
    assert bx.shape[1:] == (lstm.SEQ_LEN, lstm.BOUNCE_IN) and len(bx) == len(by) > 50
    assert np.all(np.isfinite(by))
    assert np.median(np.abs(by[:, 0])) < 0.02  # bounce time [s]
    assert np.median(np.linalg.norm(by[:, 1:3], axis=1)) < 0.1  # bounce point [m]


def test_saved_model_reloads_to_identical_outputs(tmp_path):
    """A saved state dict loads with weights_only=True and gives bit-identical outputs."""
    torch.manual_seed(3)
    model = lstm.DualLSTM()
    x = torch.randn(4, lstm.SEQ_LEN, lstm.FLIGHT_IN)
    model.flight.set_scaling(np.random.default_rng(0).normal(size=(50, lstm.SEQ_LEN, lstm.FLIGHT_IN)),
                             np.random.default_rng(1).normal(size=(50, lstm.FLIGHT_OUT)))  # fmt: skip
    model.eval()
    path = tmp_path / "w.pt"
    lstm.save(model, str(path))
    again = lstm.load(str(path))
    with torch.no_grad():
        assert torch.equal(model.flight(x), again.flight(x))
    state = torch.load(path, weights_only=True)
    assert "flight.in_std" in state


def test_config_shape_is_the_papers():
    """Defaults: 50 hidden units, 3 layers, sequence length 15; training batch 20 and 10 000 steps."""
    c, t = lstm.LSTMConfig(), tr.TrainConfig()
    assert (c.hidden, c.layers, c.seq_len, t.batch, t.steps) == (50, 3, 15, 20, 10_000)
    assert lstm.DualLSTM().flight.lstm.num_layers == 3


def test_fast_inference_equals_forward():
    """`infer` (the direct fused-kernel call) gives `forward`'s outputs to float32 precision."""
    torch.manual_seed(0)
    net = lstm.DualLSTM().bounce.eval()
    x = torch.randn(3, lstm.SEQ_LEN, lstm.BOUNCE_IN)
    with torch.inference_mode():
        torch.testing.assert_close(net.infer(x), net(x))
