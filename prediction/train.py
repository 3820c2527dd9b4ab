"""Training the dual LSTM on simulated and on real recorded flights.

From trajectories (simulated ones from `sim.dataset`, real recorded ones from
`prediction.real_flights`, passed in as plain objects with the `TrajectoryLike` fields) the filter is
run over each observation stream exactly as at run time; every update with a full window before
the ball reaches the hitting plane is one example:

- flight network: target = true state - filter state (p, v, w);
- LSTM-only ablation: target = true positions at the fixed lead times - newest observation;
- bounce network (trained second, on the flight network's corrected states): target = true first
  bounce - the physics model's bounce from the corrected state (time, x, y, rebound velocity).

Loss: Huber (smooth L1) of the standardised outputs, gross outliers of the targets dropped; AdamW
with a cosine schedule; the paper's batch 20 and 10 000 steps; early stopping on the held-out
flights keeps the best validated weights.

Real flights (DESIGN.md "Prediction": the networks correct the physics model's error on real balls;
`ttbot train --tracks`). With a few dozen recorded tracks the state-space targets above overfit at
once (a flight network trained on them never predicted the held-out tracks better than no
correction), so on real data:

- position space (`extract(..., leads=True)`): the flight network learns J out = true - physics
  position at 20 ... 300 ms ahead (`lead_targets`: J the Jacobian of the physics model's predicted
  positions with respect to the state), the bounce network the same for the rebound flight with
  respect to its correction (`bounce_lead_targets`). A correction is judged by where it makes the
  model fly, and nothing is asked of the spin that the flight's next 0.3 s does not show;
- early stopping on the prediction error of the held-out real tracks (`track_metric`, `fit`'s
  `val_metric`), each network also tried switched off: a network that does not help is off;
- a regulariser: Gaussian noise on the standardised inputs (`TrainConfig.input_noise`), training
  tracks also mirrored in y = 0 (`real_flights.mirrored`), a lower learning rate, each network
  starting from no correction (`zero_head`).

`train_all(..., init=prior)` fine-tunes networks pre-trained on simulated flights (their
standardisation kept, so that the prior is where training starts), `concat` mixes simulated and real
examples with per-example sampling weights (`weight`).
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import torch
from numpy.typing import NDArray

from prediction import lstm, track_eval
from prediction.estimator import BallEstimator, EstimatorConfig
from prediction.physics import PhysicsConfig, rollout
from prediction.predictor import PredictorConfig
from prediction.track_eval import RecordedTrack
from ttbot.config import check_positive, check_range

FloatArray = NDArray[np.float64]
LEADS_S = np.arange(1, 16) * 0.02  # the flight network's position-space targets: 20 ... 300 ms ahead [s]
LEAD_DT_S = 0.01  # their rollouts' RK4 step [s]
LEAD_SCALE_M = 0.01  # their loss's unit [m] (Huber: quadratic below it)


class TrajectoryLike(Protocol):
    """What `extract` reads from a flight (`sim.dataset.Trajectory`, `prediction.real_flights.RealFlight`):
    true-state times [s] (K,), positions [m], velocities [m/s], spins [rad/s] (K, 3); the first bounce
    (time [s], centre [m], NaN if none); the end of the examples (hit_t [s]); the observations
    (times [s] (M,), centres [m] (M, 3)); optionally `rebound_vel` [m/s], the velocity just after the
    bounce (else it is read from `vel` after it)."""

    @property
    def times(self) -> FloatArray: ...
    @property
    def pos(self) -> FloatArray: ...
    @property
    def vel(self) -> FloatArray: ...
    @property
    def spin(self) -> FloatArray: ...
    @property
    def bounce_t(self) -> float: ...
    @property
    def bounce_pos(self) -> FloatArray: ...
    @property
    def hit_t(self) -> float: ...
    @property
    def obs_t(self) -> FloatArray: ...
    @property
    def obs_xyz(self) -> FloatArray: ...

    def true_pos(self, t: float) -> FloatArray: ...


def _rebound_of(tr: TrajectoryLike, g: float) -> FloatArray:
    """The flight's own rebound velocity (`rebound_vel`, real flights) if it has one, else `_true_rebound`."""
    own = getattr(tr, "rebound_vel", None)
    if own is not None:
        return np.asarray(own, dtype=np.float64)
    return _true_rebound(tr, g)


@dataclass(frozen=True, kw_only=True)
class TrainConfig:
    """Training settings (the paper's Table 3 where it gives them).

    Attributes:
        steps: optimiser steps per network [-]. batch: batch size [-]. lr: Adam learning rate [-].
        seed: torch seed.
        every: keep every n-th filter update as an example [-].
        weight_decay: AdamW weight decay [-].
        val_every: steps between validations; the best validated weights are kept (early stopping).
        input_noise: Gaussian noise added to each standardised input while training [-] (a regulariser
            for small data sets: real tracks).
    """

    steps: int = 10_000
    batch: int = 20
    lr: float = 3e-3
    seed: int = 0
    every: int = 2
    weight_decay: float = 1e-4
    val_every: int = 500
    input_noise: float = 0.0

    def __post_init__(self) -> None:
        check_range(self, "steps", 1, 10_000_000)
        check_range(self, "batch", 1, 100_000)
        check_positive(self, "lr")
        check_range(self, "every", 1, 1000)
        check_range(self, "weight_decay", 0.0, 1.0)
        check_range(self, "val_every", 1, 10_000_000)
        check_range(self, "input_noise", 0.0, 10.0)


@dataclass
class Examples:
    """Network inputs and targets extracted from flights (arrays of N examples)."""

    flight_x: FloatArray
    flight_y: FloatArray
    pure_x: FloatArray
    pure_y: FloatArray
    bounce_idx: NDArray[np.int64]  # examples usable by the bounce network
    state: FloatArray  # filter states (N, 9)
    t_ahead_b: FloatArray  # true first bounce time - example time [s] (N,)
    bounce_xy: FloatArray  # true first bounce centre x, y [m] (N, 2)
    bounce_vout: FloatArray  # true rebound velocity [m/s] (N, 3)
    # position-space targets of the flight network (`extract(..., leads=True)`, `lead_targets`):
    lead_err: FloatArray | None = None  # true - physics position at LEADS_S [m] (N, K, 3)
    lead_jac: FloatArray | None = None  # d(physics position)/d(state) at LEADS_S (N, K, 3, 9)
    lead_mask: NDArray[np.bool_] | None = None  # lead within the recording and the same phase (N, K)
    lead_true: FloatArray | None = None  # true positions at LEADS_S [m] (N, K, 3)
    lead_in: NDArray[np.bool_] | None = None  # lead within the recording (N, K)

    def __len__(self) -> int:
        return len(self.flight_x)


def concat(parts: Sequence[Examples]) -> Examples:
    """The examples of `parts` one after the other (bounce indices shifted; position-space targets
    kept where every part has them)."""
    offsets = np.cumsum([0] + [len(p) for p in parts[:-1]])

    def cat(name: str) -> Any:
        arrays = [getattr(p, name) for p in parts]
        return None if any(a is None for a in arrays) else np.concatenate(arrays)

    return Examples(
        flight_x=cat("flight_x"),
        flight_y=cat("flight_y"),
        pure_x=cat("pure_x"),
        pure_y=cat("pure_y"),
        bounce_idx=np.concatenate([p.bounce_idx + o for p, o in zip(parts, offsets, strict=True)]).astype(
            np.int64
        ),
        state=cat("state"),
        t_ahead_b=cat("t_ahead_b"),
        bounce_xy=cat("bounce_xy"),
        bounce_vout=cat("bounce_vout"),
        lead_err=cat("lead_err"),
        lead_jac=cat("lead_jac"),
        lead_mask=cat("lead_mask"),
        lead_true=cat("lead_true"),
        lead_in=cat("lead_in"),
    )


def _true_rebound(tr: TrajectoryLike, g: float) -> FloatArray:
    """Velocity just after the first bounce [m/s]: the first sample after the contact, gravity backed out."""
    j = int(np.searchsorted(tr.times, tr.bounce_t + 0.004))
    if j >= len(tr.times):
        return np.full(3, np.nan)
    v = tr.vel[j].copy()
    v[2] += g * (tr.times[j] - tr.bounce_t)
    return v


def extract(
    trajs: Sequence[TrajectoryLike], est_cfg: EstimatorConfig, every: int = 2, *, leads: bool = False
) -> Examples:
    """Run the filter over each flight's observations and collect examples (see the module doc);
    `leads`: the flight network's position-space targets too (`lead_targets`)."""
    fx, fy, px, py, st, tb, bxy, bv, bidx = [], [], [], [], [], [], [], [], []
    l_true, l_mask, l_in = [], [], []
    g = est_cfg.physics.gravity_mps2
    lead = np.arange(1, lstm.N_PURE + 1) * lstm.PURE_DT_S
    for tr in trajs:
        if math.isnan(tr.hit_t):
            continue
        rebound = _rebound_of(tr, g) if not math.isnan(tr.bounce_t) else np.full(3, np.nan)
        est = BallEstimator(est_cfg)
        k = 0
        for t, z in zip(tr.obs_t, tr.obs_xyz, strict=True):
            if not est.update(float(t), z):
                continue
            e = est.estimate()
            if e is None or e.n_obs < lstm.SEQ_LEN or e.t >= tr.hit_t or e.t != float(t):
                continue
            k += 1
            if k % every:
                continue
            win_t, win_xyz = est.window(lstm.SEQ_LEN)
            state = np.concatenate([e.pos, e.vel, e.spin])
            truth = np.concatenate(
                [tr.true_pos(e.t)]
                + [[np.interp(e.t, tr.times, a[:, i]) for i in range(3)] for a in (tr.vel, tr.spin)]
            )
            fx.append(lstm.flight_features(win_t, win_xyz, e.t, state, e.cov, est.bounced))
            fy.append(truth - state)
            px.append(lstm.pure_features(win_t, win_xyz, e.t))
            py.append((np.stack([tr.true_pos(e.t + d) for d in lead]) - win_xyz[-1]).reshape(-1))
            st.append(state)
            ahead = tr.bounce_t - e.t
            tb.append(ahead)
            bxy.append(tr.bounce_pos[0:2])
            bv.append(rebound)
            if not est.bounced and ahead > 0 and np.all(np.isfinite(rebound)):
                bidx.append(len(fx) - 1)
            if leads:
                tt = e.t + LEADS_S
                if math.isnan(tr.bounce_t):
                    same = np.full(tt.size, not est.bounced)
                else:
                    same = (tt >= tr.bounce_t) if est.bounced else (tt < tr.bounce_t)
                l_in.append(tt <= tr.times[-1])
                l_mask.append(same & l_in[-1])
                l_true.append(np.stack([tr.true_pos(float(x)) for x in tt]))
    if not fx:
        raise ValueError("no examples: no flight crossed the hitting plane with a full observation window")
    ex = Examples(
        np.array(fx), np.array(fy), np.array(px), np.array(py), np.array(bidx, dtype=np.int64),
        np.array(st), np.array(tb), np.array(bxy), np.array(bv),
    )  # fmt: skip
    if leads:
        ex.lead_err, ex.lead_jac = lead_targets(ex.state, np.array(l_true), est_cfg.physics)
        ex.lead_mask, ex.lead_true, ex.lead_in = np.array(l_mask), np.array(l_true), np.array(l_in)
    return ex


def lead_targets(
    state: FloatArray, truth: FloatArray, cfg: PhysicsConfig, chunk: int = 2048
) -> tuple[FloatArray, FloatArray]:
    """The flight network's position-space targets: for filter states (N, 9) and the true positions
    (N, K, 3) at `LEADS_S` after them, the physics model's error there (true - predicted) [m] and the
    predicted positions' Jacobian with respect to the state (N, K, 3, 9) (forward differences; free
    flight, the leads being in the state's own phase of the flight).

    The flight network is trained to make J dx = error: to move the state the rollout starts from
    so that the physics model flies where the ball went, the physics model's bias on these flights,
    which is what it corrects at run time (`prediction.real_flights`: the state itself is known only
    through the model on real tracks, and in position space nothing is asked of the spin that the
    next 0.3 s of flight cannot tell).
    """
    from dataclasses import replace

    fcfg = replace(cfg, dt_s=LEAD_DT_S)
    per = round(LEADS_S[0] / LEAD_DT_S)
    eps = np.array([1e-3] * 3 + [1e-2] * 3 + [5.0] * 3)
    err, jac = [], []
    for s in range(0, len(state), chunk):
        x = state[s : s + chunk]
        n = len(x)
        b = np.repeat(x[None], 10, axis=0)
        for q in range(9):
            b[q + 1, :, q] += eps[q]
        b = b.reshape(-1, 9)
        r = rollout(b[:, 0:3], b[:, 3:6], b[:, 6:9], duration_s=float(LEADS_S[-1]), cfg=fcfg, bounces=False)
        pos = r.pos[:, per::per][:, : LEADS_S.size].reshape(10, n, LEADS_S.size, 3)
        err.append(truth[s : s + chunk] - pos[0])
        jac.append(np.stack([(pos[q + 1] - pos[0]) / eps[q] for q in range(9)], axis=-1))
    return np.concatenate(err), np.concatenate(jac)


def bounce_examples(
    ex: Examples, flight_corr: FloatArray, cfg: PhysicsConfig, horizon_s: float
) -> tuple[FloatArray, FloatArray]:
    """Bounce-network inputs and targets from the flight-corrected states of the usable examples."""
    feats, tgt, _, _ = _bounce_set(ex, flight_corr, cfg, horizon_s)
    return feats, tgt


def _bounce_set(
    ex: Examples, flight_corr: FloatArray, cfg: PhysicsConfig, horizon_s: float
) -> tuple[
    FloatArray, FloatArray, NDArray[np.int64], tuple[FloatArray, FloatArray, NDArray[np.bool_]] | None
]:
    """`bounce_examples`; for each of its rows the index of the example it came from; and where `ex`
    has them, its rows' position-space targets (`bounce_lead_targets`)."""
    idx = ex.bounce_idx
    if idx.size == 0:
        return np.zeros((0, lstm.SEQ_LEN, lstm.BOUNCE_IN)), np.zeros((0, lstm.BOUNCE_OUT)), idx, None
    x = ex.state[idx] + flight_corr[idx]
    bt, bp, bvo, bwo = [], [], [], []
    for s in range(0, len(idx), 4096):
        r = rollout(
            x[s : s + 4096, 0:3], x[s : s + 4096, 3:6], x[s : s + 4096, 6:9], duration_s=horizon_s, cfg=cfg
        )
        bt.append(r.bounce_t)
        bp.append(r.bounce_pos)
        bvo.append(r.bounce_vel_out)
        bwo.append(r.bounce_spin_out)
    t_b, p_b, v_b, w_b = np.concatenate(bt), np.concatenate(bp), np.concatenate(bvo), np.concatenate(bwo)
    ok = np.isfinite(t_b)
    feats = np.array(
        [lstm.bounce_features(ex.flight_x[i], t_b[j], p_b[j], v_b[j]) for j, i in enumerate(idx) if ok[j]]
    ).reshape(-1, lstm.SEQ_LEN, lstm.BOUNCE_IN)
    tgt = np.concatenate(
        [
            (ex.t_ahead_b[idx] - t_b)[:, None],
            ex.bounce_xy[idx] - p_b[:, 0:2],
            ex.bounce_vout[idx] - v_b,
        ],
        axis=1,
    )[ok]
    lead = None
    if ex.lead_true is not None and ex.lead_in is not None:
        rows = idx[ok]
        lead = bounce_lead_targets(
            t_b[ok], p_b[ok], v_b[ok], w_b[ok], ex.t_ahead_b[rows], ex.lead_true[rows], ex.lead_in[rows], cfg
        )
    return feats, tgt, idx[ok], lead


def bounce_lead_targets(
    t_b: FloatArray,
    p_b: FloatArray,
    v_b: FloatArray,
    w_b: FloatArray,
    t_true: FloatArray,
    truth: FloatArray,
    inside: NDArray[np.bool_],
    cfg: PhysicsConfig,
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """The bounce network's position-space targets, as `lead_targets` for the flight network: for the
    physics model's bounces (time after the example [s] (M,), centre [m], rebound velocity [m/s] and
    spin [rad/s] (M, 3)) and the true positions (M, K, 3) at `LEADS_S`, the Jacobian (M, K, 3, 6) of
    the rebound flight's positions with respect to the correction (dt, dx, dy, dv), the error
    (true - predicted) [m] (M, K, 3) and the mask of the leads after both the model's and the true
    bounce (`t_true` [s] after the example) and within the recording (`inside`)."""
    from dataclasses import replace

    fcfg = replace(cfg, dt_s=LEAD_DT_S)
    m, k = truth.shape[0], LEADS_S.size
    u = LEADS_S[None, :] - t_b[:, None]  # time after the model's bounce [s] (M, K)
    mask = inside & (u > 0.005) & (LEADS_S[None, :] > t_true[:, None] + 0.005)
    eps = 1e-2
    b = np.repeat(v_b[None], 4, axis=0)
    for q in range(3):
        b[q + 1, :, q] += eps
    span = float(LEADS_S[-1]) + LEAD_DT_S
    r = rollout(
        np.tile(p_b, (4, 1)), b.reshape(-1, 3), np.tile(w_b, (4, 1)), duration_s=span, cfg=fcfg, bounces=False
    )
    uu = np.clip(u, 0.0, r.times[-1] - 1e-9) / LEAD_DT_S
    j = np.minimum(uu.astype(int), r.times.size - 2)
    f = (uu - j)[None, ..., None]
    rows = np.arange(4 * m).reshape(4, m)[..., None]
    jj = np.broadcast_to(j[None], (4, m, k))
    pos = r.pos[rows, jj] * (1 - f) + r.pos[rows, jj + 1] * f  # (4, M, K, 3)
    vel = r.vel[rows[0], jj[0]] * (1 - f[0]) + r.vel[rows[0], jj[0] + 1] * f[0]
    jac = np.zeros((m, k, 3, 6))
    jac[..., 0] = -vel  # a later bounce: the rebound flight starts later
    jac[..., 0, 1] = 1.0  # the flight's positions move with its start (no force depends on position)
    jac[..., 1, 2] = 1.0
    for q in range(3):
        jac[..., 3 + q] = (pos[q + 1] - pos[0]) / eps
    return jac, truth - pos[0], mask


def fit(
    net: lstm.CorrectionLSTM,
    x: FloatArray,
    y: FloatArray,
    xv: FloatArray,
    yv: FloatArray,
    cfg: TrainConfig,
    name: str,
    progress: Callable[[int, float], None] | None = None,
    *,
    rescale: bool = True,
    weight: FloatArray | None = None,
    zero_head: bool = False,
    val_metric: Callable[[], float] | None = None,
    lead: tuple[FloatArray, FloatArray, NDArray[np.bool_]] | None = None,
) -> dict[str, float]:
    """Train one network; returns the initial and final validation loss (standardised Huber) and time.

    `rescale`: standardise with the training set's statistics (False: keep the network's own, e.g.
    those of a pre-trained prior being fine-tuned). `weight`: relative probability of each training
    example in a batch (None: uniform). `zero_head`: start from no correction at all (`zero_output`,
    after the scaling is set). `lead`: the flight network's position-space targets of the training
    examples (Jacobians, errors, mask: `lead_targets`); the loss is then the Huber loss of J out - error
    in units of `LEAD_SCALE_M`, summed over x, y, z and averaged over the valid leads.

    `val_metric`: what early stopping minimises instead of the validation loss (e.g. the prediction
    error on held-out real tracks, `track_metric`). It is also taken with the network's output forced
    to zero (no correction, `zero_output`), the candidate kept where nothing trained does better
    (`best_step` -1): a network that does not help on the held-out data is switched off.
    """
    torch.set_num_threads(1)
    torch.manual_seed(cfg.seed)
    keep, keep_v = _inliers(y, y), _inliers(y, yv)
    x, y, xv, yv = x[keep], y[keep], xv[keep_v], yv[keep_v]
    if len(x) == 0 or len(xv) == 0:
        raise ValueError(f"{name}: no training or no validation examples")
    probs = None if weight is None else torch.as_tensor(weight[keep], dtype=torch.float64)
    if rescale:
        net.set_scaling(x, y)
    if zero_head:
        zero_output(net)
    if lead is not None:
        jt, et, mt = (torch.as_tensor(a[keep], dtype=torch.float32) for a in lead)
    xt, yt = torch.as_tensor(x, dtype=torch.float32), torch.as_tensor(y, dtype=torch.float32)
    xvt, yvt = torch.as_tensor(xv, dtype=torch.float32), torch.as_tensor(yv, dtype=torch.float32)
    mean, std = net.out_mean, net.out_std
    ynorm = (yt - mean) / std
    yvnorm = (yvt - mean) / std

    def val_loss() -> float:
        net.eval()
        with torch.no_grad():
            out = torch.cat([net.forward_normalised(xvt[i : i + 2048]) for i in range(0, len(xvt), 2048)])
            loss = float(torch.nn.functional.smooth_l1_loss(out, yvnorm))
        net.train()
        return loss

    opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=cfg.steps, eta_min=cfg.lr * 0.05)
    gen = torch.Generator().manual_seed(cfg.seed)

    def score() -> float:
        if val_metric is None:
            return val_loss()
        net.eval()
        v = val_metric()
        net.train()
        return v

    v0 = val_loss()
    start = copy.deepcopy(net.state_dict())
    metric0 = score()
    best, best_step, best_state = metric0, 0, start
    if val_metric is not None:
        zero_output(net)
        off = score()
        if off < best:
            best, best_step, best_state = off, -1, copy.deepcopy(net.state_dict())
        net.load_state_dict(start)
    net.train()
    t0 = time.perf_counter()
    train_loss = float("nan")
    for step in range(cfg.steps):
        if probs is None:
            idx = torch.randint(0, len(xt), (cfg.batch,), generator=gen)
        else:
            idx = torch.multinomial(probs, cfg.batch, replacement=True, generator=gen)
        xb = xt[idx]
        if cfg.input_noise > 0:
            xb = xb + cfg.input_noise * net.in_std * torch.randn(xb.shape, generator=gen)
        if lead is None:
            loss = torch.nn.functional.smooth_l1_loss(net.forward_normalised(xb), ynorm[idx])
        else:
            corr = net.forward_normalised(xb) * std + mean  # the state correction [m, m/s, rad/s]
            r = (torch.einsum("bkci,bi->bkc", jt[idx], corr) - et[idx]) / LEAD_SCALE_M
            per_lead = torch.nn.functional.smooth_l1_loss(r, torch.zeros_like(r), reduction="none").sum(-1)
            m = mt[idx]
            loss = (per_lead * m).sum() / m.sum().clamp(min=1.0)
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        train_loss = 0.98 * train_loss + 0.02 * loss.item() if step else loss.item()
        if progress is not None:
            progress(step, train_loss)
        if (step + 1) % cfg.val_every == 0 or step + 1 == cfg.steps:
            v = score()
            if v < best:
                best, best_step, best_state = v, step + 1, copy.deepcopy(net.state_dict())
    net.load_state_dict(best_state)  # early stopping on the held-out flights
    net.eval()
    extra = {} if val_metric is None else {"val_metric_initial": metric0, "val_metric_best": best}
    return {
        **extra,
        "val_loss_initial": v0,
        "val_loss_final": val_loss(),
        "best_step": float(best_step),
        "train_loss": train_loss,
        "seconds": time.perf_counter() - t0,
        "examples": float(len(x)),
        "val_examples": float(len(xv)),
    }


def train_all(
    train: Examples,
    val: Examples,
    cfg: TrainConfig,
    est_cfg: EstimatorConfig,
    horizon_s: float = 0.8,
    lstm_cfg: lstm.LSTMConfig | None = None,
    progress: Callable[[str, int, float], None] | None = None,
    *,
    init: lstm.DualLSTM | None = None,
    weight: FloatArray | None = None,
    train_pure: bool = True,
    zero_head: bool = False,
    val_metric: Callable[[lstm.DualLSTM], float] | None = None,
    train_flight: bool = True,
) -> tuple[lstm.DualLSTM, dict[str, Any]]:
    """Train the flight, ablation and bounce networks in turn; metrics per network.

    `init`: start from (a copy of) these networks, their standardisation kept (fine-tuning a prior).
    `weight`: per training example, its relative probability in a batch. `train_pure`: train the
    ablation network too (False: keep `init`'s, or the untrained one). `zero_head`: start each
    network from no correction (`fit`). Where `train` has position-space targets (`extract(...,
    leads=True)`) the flight network learns from them. `val_metric(model)`: early stopping of the flight
    and bounce networks on it (`fit`); the flight network is judged with the bounce network switched
    off, the bounce network behind the chosen flight network. `train_flight` False: keep `init`'s flight
    and ablation networks as they are and train a new bounce network behind them (its own scaling,
    from no correction).
    """
    if not train_flight and init is None:
        raise ValueError("train_flight=False keeps the flight network of `init`: give init")
    torch.manual_seed(cfg.seed)  # the networks' initial weights: torch's own seed differs per process
    model = copy.deepcopy(init) if init is not None else lstm.DualLSTM(lstm_cfg)
    model.train()
    rescale = init is None
    metrics: dict[str, Any] = {}

    def prog(name: str) -> Callable[[int, float], None] | None:
        return None if progress is None else (lambda s, loss: progress(name, s, loss))

    def judge() -> Callable[[], float] | None:
        return None if val_metric is None else (lambda: val_metric(model))

    if train_flight:
        bounce_state = copy.deepcopy(model.bounce.state_dict())
        if val_metric is not None:
            zero_output(model.bounce)
        lead = None
        if train.lead_err is not None and train.lead_jac is not None and train.lead_mask is not None:
            lead = (train.lead_jac, train.lead_err, train.lead_mask)
        metrics["flight"] = fit(
            model.flight, train.flight_x, train.flight_y, val.flight_x, val.flight_y, cfg, "flight",
            prog("flight"), rescale=rescale, weight=weight, zero_head=zero_head, val_metric=judge(),
            lead=lead,
        )  # fmt: skip
        model.bounce.load_state_dict(bounce_state)
    else:  # a new bounce network, its weights drawn from the seed set above (a deep copy draws none)
        metrics["flight"] = {"trained": False}
        model.bounce = lstm.CorrectionLSTM(lstm.BOUNCE_IN, lstm.BOUNCE_OUT, model.config)
    if train_pure and train_flight:
        metrics["pure"] = fit(
            model.pure, train.pure_x, train.pure_y, val.pure_x, val.pure_y, cfg, "pure", prog("pure"),
            rescale=rescale, weight=weight, zero_head=zero_head,
        )  # fmt: skip
    else:
        metrics["pure"] = {"trained": False}
    with torch.no_grad():
        fc_tr = _batched(model.flight, train.flight_x)
        fc_va = _batched(model.flight, val.flight_x)
    bx, by, rows, blead = _bounce_set(train, fc_tr, est_cfg.physics, horizon_s)
    bxv, byv, _, _ = _bounce_set(val, fc_va, est_cfg.physics, horizon_s)
    bw = None if weight is None else weight[rows]
    new_bounce = not train_flight  # its own scaling, from no correction
    metrics["bounce"] = fit(
        model.bounce, bx, by, bxv, byv, cfg, "bounce", prog("bounce"), rescale=rescale or new_bounce,
        weight=bw, zero_head=zero_head or new_bounce, val_metric=judge(), lead=blead,
    )  # fmt: skip
    model.eval()
    return model, metrics


def track_metric(
    tracks: Sequence[RecordedTrack], config: PredictorConfig | None = None
) -> Callable[[lstm.DualLSTM], float]:
    """`val_metric` on recorded tracks: the hybrid's median error over the physics model's
    (`track_eval.score`), averaged over the leads 100, 200, 300 ms; below 1 where the networks help."""
    phys = track_eval.score(tracks, config=config, modes=("physics",))
    leads = track_eval.LEADS_MS
    ref = [float(np.median(phys.error_mm["physics"][phys.lead_ms == lead])) for lead in leads]

    def metric(model: lstm.DualLSTM) -> float:
        s = track_eval.score(tracks, model, config, modes=("hybrid",))
        e = s.error_mm["hybrid"]
        return float(
            np.mean([np.median(e[s.lead_ms == lead]) / r for lead, r in zip(leads, ref, strict=True)])
        )

    return metric


def zero_output(net: lstm.CorrectionLSTM) -> None:
    """Make `net` output zero whatever its input (no correction): the output layer's weights zeroed,
    its bias the standardised zero."""
    with torch.no_grad():
        net.head.weight.zero_()
        net.head.bias.copy_(-net.out_mean / net.out_std)


def _inliers(ref: FloatArray, y: FloatArray, k: float = 8.0) -> NDArray[np.bool_]:
    """Rows of `y` within k robust standard deviations (1.4826 MAD of `ref`) of `ref`'s column medians.

    A handful of examples where the filter has not yet locked on (a bounce predicted off the edge of
    the table, a track just restarted) have targets tens of standard deviations out; they would
    dominate the scaling.
    """
    med = np.median(ref, axis=0)
    mad = 1.4826 * np.median(np.abs(ref - med), axis=0) + 1e-9
    return np.all(np.abs(y - med) <= k * mad, axis=1)


def _batched(net: lstm.CorrectionLSTM, x: FloatArray) -> FloatArray:
    net.eval()
    xt = torch.as_tensor(x, dtype=torch.float32)
    out = torch.cat([net(xt[i : i + 4096]) for i in range(0, len(xt), 4096)])
    return out.double().numpy()
