"""Training the dual LSTM's networks on the examples of `prediction.train`.

Loss: Huber (smooth L1) of the standardised outputs, gross outliers of the targets dropped; with
position-space targets, the Huber loss of J out - error in units of `LEAD_SCALE_M`. AdamW with a
cosine schedule; the paper's batch 20 and 10 000 steps; early stopping on the held-out flights
keeps the best validated weights (`fit`). `train_all` trains the flight, ablation and bounce
networks in turn.

On real tracks (`ttbot train --tracks`, where a few dozen recorded tracks are the data):

- early stopping on the prediction error of the held-out real tracks (`track_eval.track_metric`,
  `fit`'s `val_metric`), each network also tried switched off: a network that does not help is off;
- a regulariser: Gaussian noise on the standardised inputs (`TrainConfig.input_noise`), training
  tracks also mirrored in y = 0 (`real_flights.mirrored`), a lower learning rate, each network
  starting from no correction (`zero_head`).

`train_all(..., init=prior)` fine-tunes networks pre-trained on simulated flights (their
standardisation kept, so that the prior is where training starts), `train.concat` mixes simulated
and real examples with per-example sampling weights (`weight`).
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np
import torch
from numpy.typing import NDArray

from prediction import lstm
from prediction.estimator import EstimatorConfig
from prediction.physics import PhysicsConfig
from prediction.train import Examples, TrainConfig, bounce_set

FloatArray = NDArray[np.float64]
LEAD_SCALE_M = 0.01  # the position-space targets' loss unit [m] (Huber: quadratic below it)
Lead = tuple[FloatArray, FloatArray, NDArray[np.bool_]]  # Jacobians, errors, mask (`train.lead_targets`)


class _Tensors(NamedTuple):
    """One network's examples as float32 tensors, outliers dropped: training inputs `x` and targets `y`,
    validation inputs `xv` and targets `yv` (targets standardised by the network's output scaling),
    each training example's sampling probability (None: uniform) and its position-space targets."""

    x: torch.Tensor
    y: torch.Tensor
    xv: torch.Tensor
    yv: torch.Tensor
    probs: torch.Tensor | None
    lead: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None


class _Best:
    """The best validated candidate so far: its score, its step (0: the start, -1: no correction) and
    a copy of its weights."""

    def __init__(self, score: float, step: int, state: dict[str, Any]) -> None:
        self.score, self.step, self.state = score, step, state

    def offer(self, score: float, step: int, net: lstm.CorrectionLSTM) -> None:
        """Keep `net`'s weights as they are now where `score` beats the best."""
        if score < self.score:
            self.score, self.step, self.state = score, step, copy.deepcopy(net.state_dict())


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
    lead: Lead | None = None,
) -> dict[str, float]:
    """Train one network; returns the initial and final validation loss (standardised Huber) and time.

    `rescale`: standardise with the training set's statistics (False: keep the network's own, e.g.
    those of a pre-trained prior being fine-tuned). `weight`: relative probability of each training
    example in a batch (None: uniform). `zero_head`: start from no correction at all (`zero_output`,
    after the scaling is set). `lead`: the flight network's position-space targets of the training
    examples (Jacobians, errors, mask: `train.lead_targets`); the loss is then the Huber loss of
    J out - error in units of `LEAD_SCALE_M`, summed over x, y, z and averaged over the valid leads.

    `val_metric`: what early stopping minimises instead of the validation loss (e.g. the prediction
    error on held-out real tracks, `track_eval.track_metric`). It is also taken with the network's
    output forced to zero (no correction, `zero_output`), the candidate kept where nothing trained
    does better (`best_step` -1): a network that does not help on the held-out data is switched off.
    """
    torch.set_num_threads(1)
    torch.manual_seed(cfg.seed)
    data = _tensors(net, x, y, xv, yv, name, weight=weight, lead=lead, rescale=rescale, zero_head=zero_head)
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=cfg.steps, eta_min=cfg.lr * 0.05)
    gen = torch.Generator().manual_seed(cfg.seed)
    v0 = _val_loss(net, data)
    metric0, best = _starting_point(net, data, val_metric)
    net.train()
    t0 = time.perf_counter()
    train_loss = float("nan")
    for step in range(cfg.steps):
        loss = _train_step(net, data, cfg, gen, opt, sched)
        train_loss = 0.98 * train_loss + 0.02 * loss if step else loss
        if progress is not None:
            progress(step, train_loss)
        if (step + 1) % cfg.val_every == 0 or step + 1 == cfg.steps:
            best.offer(_score(net, data, val_metric), step + 1, net)
    net.load_state_dict(best.state)  # early stopping on the held-out flights
    net.eval()
    return {
        **({} if val_metric is None else {"val_metric_initial": metric0, "val_metric_best": best.score}),
        "val_loss_initial": v0,
        "val_loss_final": _val_loss(net, data),
        "best_step": float(best.step),
        "train_loss": train_loss,
        "seconds": time.perf_counter() - t0,
        "examples": float(len(data.x)),
        "val_examples": float(len(data.xv)),
    }


def _tensors(
    net: lstm.CorrectionLSTM,
    x: FloatArray,
    y: FloatArray,
    xv: FloatArray,
    yv: FloatArray,
    name: str,
    *,
    weight: FloatArray | None,
    lead: Lead | None,
    rescale: bool,
    zero_head: bool,
) -> _Tensors:
    """`fit`'s examples as tensors (`_Tensors`), gross outliers of the targets dropped (`_inliers`);
    the network's scaling set from them where `rescale`, its output zeroed where `zero_head`."""
    keep, keep_v = _inliers(y, y), _inliers(y, yv)
    x, y, xv, yv = x[keep], y[keep], xv[keep_v], yv[keep_v]
    if len(x) == 0 or len(xv) == 0:
        raise ValueError(f"{name}: no training or no validation examples")
    probs = None if weight is None else torch.as_tensor(weight[keep], dtype=torch.float64)
    if rescale:
        net.set_scaling(x, y)
    if zero_head:
        zero_output(net)
    lead_t = None
    if lead is not None:
        jt, et, mt = (torch.as_tensor(a[keep], dtype=torch.float32) for a in lead)
        lead_t = (jt, et, mt)
    xt, yt = torch.as_tensor(x, dtype=torch.float32), torch.as_tensor(y, dtype=torch.float32)
    xvt, yvt = torch.as_tensor(xv, dtype=torch.float32), torch.as_tensor(yv, dtype=torch.float32)
    mean, std = net.out_mean, net.out_std
    return _Tensors(xt, (yt - mean) / std, xvt, (yvt - mean) / std, probs, lead_t)


def _val_loss(net: lstm.CorrectionLSTM, data: _Tensors) -> float:
    """The standardised Huber loss on the validation examples (in eval mode, left in train mode)."""
    net.eval()
    with torch.no_grad():
        out = torch.cat([net.forward_normalised(data.xv[i : i + 2048]) for i in range(0, len(data.xv), 2048)])
        loss = float(torch.nn.functional.smooth_l1_loss(out, data.yv))
    net.train()
    return loss


def _score(net: lstm.CorrectionLSTM, data: _Tensors, val_metric: Callable[[], float] | None) -> float:
    """What early stopping minimises: `val_metric` (in eval mode) if given, else the validation loss."""
    if val_metric is None:
        return _val_loss(net, data)
    net.eval()
    v = val_metric()
    net.train()
    return v


def _starting_point(
    net: lstm.CorrectionLSTM, data: _Tensors, val_metric: Callable[[], float] | None
) -> tuple[float, _Best]:
    """The untrained network's score, and the best candidate before training: the network as it
    starts (step 0) or, with a `val_metric`, no correction (step -1) where that scores better."""
    start = copy.deepcopy(net.state_dict())
    metric0 = _score(net, data, val_metric)
    best = _Best(metric0, 0, start)
    if val_metric is not None:
        zero_output(net)
        best.offer(_score(net, data, val_metric), -1, net)
        net.load_state_dict(start)
    return metric0, best


def _train_step(
    net: lstm.CorrectionLSTM,
    data: _Tensors,
    cfg: TrainConfig,
    gen: torch.Generator,
    opt: torch.optim.Optimizer,
    sched: torch.optim.lr_scheduler.LRScheduler,
) -> float:
    """One optimiser step on a batch drawn by `gen` (its examples, then the input noise); its loss."""
    if data.probs is None:
        idx = torch.randint(0, len(data.x), (cfg.batch,), generator=gen)
    else:
        idx = torch.multinomial(data.probs, cfg.batch, replacement=True, generator=gen)
    xb = data.x[idx]
    if cfg.input_noise > 0:
        xb = xb + cfg.input_noise * net.in_std * torch.randn(xb.shape, generator=gen)
    loss = _batch_loss(net, data, idx, xb)
    opt.zero_grad()
    loss.backward()
    opt.step()
    sched.step()
    return loss.item()


def _batch_loss(
    net: lstm.CorrectionLSTM, data: _Tensors, idx: torch.Tensor, xb: torch.Tensor
) -> torch.Tensor:
    """The loss of the batch `idx` (inputs `xb`): the standardised Huber loss of the outputs or, with
    position-space targets, that of J out - error [`LEAD_SCALE_M`] over the valid leads (`fit`)."""
    if data.lead is None:
        return torch.nn.functional.smooth_l1_loss(net.forward_normalised(xb), data.y[idx])
    jt, et, mt = data.lead
    corr = net.forward_normalised(xb) * net.out_std + net.out_mean  # the state correction [m, m/s, rad/s]
    r = (torch.einsum("bkci,bi->bkc", jt[idx], corr) - et[idx]) / LEAD_SCALE_M
    per_lead = torch.nn.functional.smooth_l1_loss(r, torch.zeros_like(r), reduction="none").sum(-1)
    m = mt[idx]
    return (per_lead * m).sum() / m.sum().clamp(min=1.0)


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
    judge = None if val_metric is None else (lambda: val_metric(model))
    run = _Run(cfg, progress, init is None, weight, zero_head, judge)
    metrics: dict[str, Any] = {}
    if train_flight:
        metrics["flight"] = _fit_flight(model, train, val, run)
    else:  # a new bounce network, its weights drawn from the seed set above (a deep copy draws none)
        metrics["flight"] = {"trained": False}
        model.bounce = lstm.CorrectionLSTM(lstm.BOUNCE_IN, lstm.BOUNCE_OUT, model.config)
    if train_pure and train_flight:
        metrics["pure"] = run.fit(
            model.pure, "pure", train.pure_x, train.pure_y, val.pure_x, val.pure_y, weight, judged=False
        )
    else:
        metrics["pure"] = {"trained": False}
    new_bounce = not train_flight  # its own scaling, from no correction
    bounce_run = run._replace(rescale=run.rescale or new_bounce, zero_head=zero_head or new_bounce)
    metrics["bounce"] = _fit_bounce(model, train, val, est_cfg.physics, horizon_s, bounce_run)
    model.eval()
    return model, metrics


class _Run(NamedTuple):
    """What `train_all` gives each network's `fit`: the settings, the progress callback (network name,
    step, loss), whether to standardise anew (`rescale`), the training examples' sampling weights,
    whether to start from no correction (`zero_head`) and the early-stopping metric (None: the
    validation loss)."""

    cfg: TrainConfig
    progress: Callable[[str, int, float], None] | None
    rescale: bool
    weight: FloatArray | None
    zero_head: bool
    val_metric: Callable[[], float] | None

    def fit(
        self,
        net: lstm.CorrectionLSTM,
        name: str,
        x: FloatArray,
        y: FloatArray,
        xv: FloatArray,
        yv: FloatArray,
        weight: FloatArray | None,
        lead: Lead | None = None,
        judged: bool = True,
    ) -> dict[str, float]:
        """`fit` the network `name` with these options, its examples weighing `weight`; early-stopped
        on `val_metric` where `judged`."""
        progress = self.progress
        named = None if progress is None else (lambda s, loss: progress(name, s, loss))
        return fit(
            net, x, y, xv, yv, self.cfg, name, named, rescale=self.rescale, weight=weight,
            zero_head=self.zero_head, val_metric=self.val_metric if judged else None, lead=lead,
        )  # fmt: skip


def _fit_flight(model: lstm.DualLSTM, train: Examples, val: Examples, run: _Run) -> dict[str, float]:
    """`train_all`'s flight network (`fit`), on its position-space targets where `train` has them;
    judged with the bounce network switched off where early stopping is on a metric (restored after)."""
    bounce_state = copy.deepcopy(model.bounce.state_dict())
    if run.val_metric is not None:
        zero_output(model.bounce)
    lead = None
    if train.lead_err is not None and train.lead_jac is not None and train.lead_mask is not None:
        lead = (train.lead_jac, train.lead_err, train.lead_mask)
    metrics = run.fit(
        model.flight, "flight", train.flight_x, train.flight_y, val.flight_x, val.flight_y, run.weight, lead
    )
    model.bounce.load_state_dict(bounce_state)
    return metrics


def _fit_bounce(
    model: lstm.DualLSTM, train: Examples, val: Examples, physics: PhysicsConfig, horizon_s: float, run: _Run
) -> dict[str, float]:
    """`train_all`'s bounce network (`fit`), behind the flight network as trained: its examples made
    from the flight-corrected states (`train.bounce_set`, rollouts of `horizon_s` [s]), each weighing
    as the example it came from."""
    with torch.no_grad():
        fc_tr = _batched(model.flight, train.flight_x)
        fc_va = _batched(model.flight, val.flight_x)
    bx, by, rows, blead = bounce_set(train, fc_tr, physics, horizon_s)
    bxv, byv, _, _ = bounce_set(val, fc_va, physics, horizon_s)
    bw = None if run.weight is None else run.weight[rows]
    return run.fit(model.bounce, "bounce", bx, by, bxv, byv, bw, blead)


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
    """`net`'s outputs for inputs `x` (float64, in batches of 4096, in eval mode)."""
    net.eval()
    xt = torch.as_tensor(x, dtype=torch.float32)
    out = torch.cat([net(xt[i : i + 4096]) for i in range(0, len(xt), 4096)])
    return out.double().numpy()
