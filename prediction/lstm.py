"""Dual LSTM bias correction of the physics prediction (and an LSTM-only ablation), in torch.

Two networks (the seed paper's "dual LSTM"; Lin et al. 2020 use one for the flight and one for the
bounce), each reading the recent observation window (sequence length 15) together with the physics
model's own estimate, each outputting a correction, so that with the networks off the predictor is
the physics model.

The window is the same length of time whatever the camera rate: the observations are read at the
15 times t - k `WINDOW_DT_S` (k = 14 ... 0, linearly interpolated between the observations), so a
network trained on 150 Hz tracks reads a 50 Hz or a 300 Hz rig's ball as it learned it
(`observation_window`). The networks are used once the track spans the window (`window_ready`);
the filter keeps its last `EstimatorConfig.history` observations (40), enough up to about 420 Hz:
a faster rig needs a longer history, or its networks never start.

- flight: correction of the filter's current state (p [m], v [m/s], w [rad/s]), the bias of the
  estimate where spin is barely observable;
- bounce: correction of the physics model's first predicted bounce (time [s], x, y [m], outgoing
  velocity [m/s]) made from the flight-corrected state, where MuJoCo's soft contact and the
  randomised restitution and friction make the impulse model wrong.

The ablation `pure` reads the window alone and outputs the future positions at fixed lead times
(every `PURE_DT_S` up to `PURE_HORIZON_S`) relative to the newest observation: networks without a
physics model.

Inputs and outputs are standardised with the training set's statistics, kept as buffers in the
state dict. Defaults from the paper's Table 3: 50 hidden units, 3 layers, sequence length 15.
"""

from __future__ import annotations

import pickle
import textwrap
from dataclasses import dataclass
from typing import cast

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn

from ttbot.config import check_range
from ttbot.errors import ConfigError

FloatArray = NDArray[np.float64]

SEQ_LEN = 15
WINDOW_DT_S = 1.0 / 150.0  # spacing of the window's samples [s]: the real training tracks' own rate
WINDOW_S = (SEQ_LEN - 1) * WINDOW_DT_S  # the window's length [s]
PURE_DT_S = 0.02
PURE_HORIZON_S = 0.8
N_PURE = round(PURE_HORIZON_S / PURE_DT_S)
FLIGHT_IN, FLIGHT_OUT = 17, 9
BOUNCE_IN, BOUNCE_OUT = FLIGHT_IN + 6, 6
PURE_IN, PURE_OUT = 4, 3 * N_PURE


@dataclass(frozen=True, kw_only=True)
class LSTMConfig:
    """Network shape (the paper's Table 3).

    Attributes:
        hidden: hidden units per layer [-]. layers: stacked LSTM layers [-]. seq_len: window length [-].
    """

    hidden: int = 50
    layers: int = 3
    seq_len: int = SEQ_LEN

    def __post_init__(self) -> None:
        check_range(self, "hidden", 1, 4096)
        check_range(self, "layers", 1, 16)
        check_range(self, "seq_len", 2, 1000)


class CorrectionLSTM(nn.Module):
    """An LSTM over a (B, T, in_dim) window whose last hidden state maps linearly to out_dim outputs.

    Inputs and outputs are in physical units; the standardisation lives in buffers.
    """

    in_mean: torch.Tensor
    in_std: torch.Tensor
    out_mean: torch.Tensor
    out_std: torch.Tensor

    def __init__(self, in_dim: int, out_dim: int, config: LSTMConfig | None = None) -> None:
        super().__init__()
        c = config or LSTMConfig()
        self.lstm = nn.LSTM(in_dim, c.hidden, c.layers, batch_first=True)
        self.head = nn.Linear(c.hidden, out_dim)
        self.register_buffer("in_mean", torch.zeros(in_dim))
        self.register_buffer("in_std", torch.ones(in_dim))
        self.register_buffer("out_mean", torch.zeros(out_dim))
        self.register_buffer("out_std", torch.ones(out_dim))

    def set_scaling(self, x: FloatArray, y: FloatArray) -> None:
        """Standardise with the statistics of inputs `x` (N, T, in) and targets `y` (N, out)."""
        flat = x.reshape(-1, x.shape[-1])
        self.in_mean.copy_(torch.as_tensor(flat.mean(0), dtype=torch.float32))
        self.in_std.copy_(torch.as_tensor(flat.std(0) + 1e-6, dtype=torch.float32))
        self.out_mean.copy_(torch.as_tensor(y.mean(0), dtype=torch.float32))
        self.out_std.copy_(torch.as_tensor(y.std(0) + 1e-6, dtype=torch.float32))

    def forward_normalised(self, x: torch.Tensor) -> torch.Tensor:
        """Standardised outputs from physical inputs (the training loss lives here)."""
        h, _ = self.lstm((x - self.in_mean) / self.in_std)
        return self.head(h[:, -1])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Outputs in physical units from physical inputs (B, T, in_dim) -> (B, out_dim)."""
        return self.forward_normalised(x) * self.out_std + self.out_mean

    def infer(self, x: torch.Tensor) -> torch.Tensor:
        """`forward` for inference (no autograd), calling the fused `torch.lstm` kernel directly: skipping
        `nn.LSTM`'s per-call checks saves about a quarter of a batch-1 call."""
        lstm = self.lstm
        h0 = torch.zeros(lstm.num_layers, x.shape[0], lstm.hidden_size)
        weights = cast(list[torch.Tensor], lstm._flat_weights)
        xn = (x - self.in_mean) / self.in_std
        # (input, hx, weights, has_biases, num_layers, dropout, train, bidirectional, batch_first)
        h, _, _ = torch.lstm(xn, (h0, h0), weights, True, lstm.num_layers, 0.0, False, False, True)
        return self.head(h[:, -1]) * self.out_std + self.out_mean


class DualLSTM(nn.Module):
    """The flight and bounce correction networks and the LSTM-only ablation."""

    def __init__(self, config: LSTMConfig | None = None) -> None:
        super().__init__()
        self.config = config or LSTMConfig()
        self.flight = CorrectionLSTM(FLIGHT_IN, FLIGHT_OUT, self.config)
        self.bounce = CorrectionLSTM(BOUNCE_IN, BOUNCE_OUT, self.config)
        self.pure = CorrectionLSTM(PURE_IN, PURE_OUT, self.config)


def window_ready(win_t: FloatArray, t: float) -> bool:
    """Whether observations at the times `win_t` [s] (oldest first) span the window that ends at `t`
    [s] (up to half a sample spacing: stamps jitter): then the networks may read it."""
    return len(win_t) >= 2 and t - float(win_t[0]) >= WINDOW_S - 0.5 * WINDOW_DT_S


def observation_window(win_t: FloatArray, win_xyz: FloatArray, t: float) -> tuple[FloatArray, FloatArray]:
    """The window the networks read: relative times [s] (SEQ_LEN,) and positions [m] (SEQ_LEN, 3) at
    t - k `WINDOW_DT_S`, k = SEQ_LEN - 1 ... 0, linearly interpolated between the observations at
    `win_t` (oldest first) and `win_xyz`; a time before the oldest observation takes the oldest (its
    time and position: front padding of a track shorter than the window). Pass every observation of
    the last `WINDOW_S` and one before it, whatever their rate."""
    win_t = np.asarray(win_t, dtype=np.float64)
    if win_t.size == 0:
        raise ValueError("empty observation window")
    at = np.maximum(t + (np.arange(SEQ_LEN) - (SEQ_LEN - 1)) * WINDOW_DT_S, win_t[0])
    xyz = np.stack([np.interp(at, win_t, win_xyz[:, k]) for k in range(3)], axis=1)
    return at - t, xyz


def flight_features(
    win_t: FloatArray,
    win_xyz: FloatArray,
    t: float,
    state: FloatArray,
    cov: FloatArray,
    bounced: bool,
) -> FloatArray:
    """Flight network input (SEQ_LEN, FLIGHT_IN).

    Per step of the window (`observation_window`): its position's offset [m] from the estimate's
    constant-velocity line through its position at `t` (gravity, drag and Magnus show as
    curvature), the time offset [s]; then, repeated on every step, the estimate (p, v, w), the log
    standard deviations of its p, v, w blocks and whether the filter has seen the bounce.
    """
    dt, xyz = observation_window(win_t, win_xyz, t)
    p, v, w = state[0:3], state[3:6], state[6:9]
    resid = xyz - (p + dt[:, None] * v)
    d = np.diag(cov)
    sd = 0.5 * np.log(np.maximum([d[0:3].mean(), d[3:6].mean(), d[6:9].mean()], 1e-12))
    const = np.concatenate([p, v, w, sd, [1.0 if bounced else 0.0]])
    return np.concatenate([resid, dt[:, None], np.repeat(const[None], SEQ_LEN, axis=0)], axis=1)


def bounce_features(flight_feat: FloatArray, t_b: float, p_b: FloatArray, v_out: FloatArray) -> FloatArray:
    """Bounce network input (SEQ_LEN, BOUNCE_IN): the flight features plus the predicted bounce
    (time ahead [s], x, y [m], outgoing velocity [m/s]) on every step."""
    extra = np.concatenate([[t_b], p_b[0:2], v_out])
    return np.concatenate([flight_feat, np.repeat(extra[None], SEQ_LEN, axis=0)], axis=1)


def pure_features(win_t: FloatArray, win_xyz: FloatArray, t: float) -> FloatArray:
    """Ablation input (SEQ_LEN, PURE_IN): positions [m] relative to the newest observation, times [s]."""
    dt, xyz = observation_window(win_t, win_xyz, t)
    return np.concatenate([xyz - xyz[-1], dt[:, None]], axis=1)


def save(model: DualLSTM, path: str) -> None:
    """Save the state dict (tensors only: loads with `weights_only=True`)."""
    torch.save(model.state_dict(), path)


def load(path: str, config: LSTMConfig | None = None) -> DualLSTM:
    """Load a `DualLSTM` saved by `save`.

    Raises:
        ConfigError: naming `path`: an empty file, not a file of tensors torch can read (random bytes),
            no state dict (a bare tensor), or the state dict of another network or shape.
    """
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except EOFError as exc:
        raise ConfigError(f"{path}: the weights file is empty or cut short") from exc
    except (pickle.UnpicklingError, RuntimeError) as exc:
        raise ConfigError(f"{path}: not a weights file torch can read ({type(exc).__name__})") from exc
    if not isinstance(state, dict):
        raise ConfigError(f"{path}: holds a {type(state).__name__}, not a state dict of named tensors")
    model = DualLSTM(config)
    try:
        model.load_state_dict(state)
    except RuntimeError as exc:  # torch lists every missing, unexpected or misshapen tensor, a line each
        why = textwrap.shorten(str(exc), 200, placeholder=" ...")
        raise ConfigError(f"{path}: not a dual-LSTM state dict of this shape: {why}") from exc
    model.eval()
    return model
