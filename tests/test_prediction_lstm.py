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
    """Short windows are front-padded to the sequence length; features have the documented widths."""
    t = np.arange(5) * 0.005
    xyz = np.stack([1.0 - 5 * t, 0 * t, 0.2 + t], axis=1)
    state = np.concatenate([xyz[-1], [-5.0, 0.0, 1.0], [0.0, -50.0, 0.0]])
    f = lstm.flight_features(t, xyz, float(t[-1]), state, np.eye(9) * 1e-4, False)
    assert f.shape == (lstm.SEQ_LEN, lstm.FLIGHT_IN)
    np.testing.assert_allclose(
        f[: lstm.SEQ_LEN - 5, 0:4], np.repeat(f[lstm.SEQ_LEN - 5 : lstm.SEQ_LEN - 4, 0:4], 10, 0)
    )
    b = lstm.bounce_features(f, 0.2, np.array([-0.5, 0.1, 0.02]), np.array([-4.0, 0.0, 2.5]))
    assert b.shape == (lstm.SEQ_LEN, lstm.BOUNCE_IN)
    assert lstm.pure_features(t, xyz, float(t[-1])).shape == (lstm.SEQ_LEN, lstm.PURE_IN)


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
