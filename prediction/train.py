"""Training examples for the dual LSTM, from simulated and from real recorded flights.

From trajectories (simulated ones from `sim.dataset`, real recorded ones from
`prediction.real_flights`, passed in as plain objects with the `TrajectoryLike` fields) the filter is
run over each observation stream exactly as at run time; every update with a full window before
the ball reaches the hitting plane is one example (`extract`):

- flight network: target = true state - filter state (p, v, w);
- LSTM-only ablation: target = true positions at the fixed lead times - newest observation;
- bounce network (trained second, on the flight network's corrected states: `bounce_set`): target =
  true first bounce - the physics model's bounce from the corrected state (time, x, y, rebound
  velocity).

Real flights (DESIGN.md "Prediction": the networks correct the physics model's error on real balls;
`ttbot train --tracks`). With a few dozen recorded tracks the state-space targets above overfit at
once (a flight network trained on them never predicted the held-out tracks better than no
correction), so on real data the targets are in position space (`extract(..., leads=True)`): the
flight network learns J out = true - physics position at 20 ... 300 ms ahead (`lead_targets`: J the
Jacobian of the physics model's predicted positions with respect to the state), the bounce network
the same for the rebound flight with respect to its correction (`bounce_lead_targets`). A correction
is judged by where it makes the model fly, and nothing is asked of the spin that the flight's next
0.3 s does not show.

`TrainConfig` holds the training's settings; how the networks learn from these examples (the loss,
early stopping on held-out real tracks, the regularisers, fine-tuning a prior on examples mixed by
`concat`): `prediction.train_loop`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from prediction import lstm
from prediction.estimator import BallEstimator, EstimatorConfig
from prediction.physics import PhysicsConfig, rollout
from ttbot.config import check_positive, check_range

FloatArray = NDArray[np.float64]
LEADS_S = np.arange(1, 16) * 0.02  # the flight network's position-space targets: 20 ... 300 ms ahead [s]
LEAD_DT_S = 0.01  # their rollouts' RK4 step [s]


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
            if e is None or e.t >= tr.hit_t or e.t != float(t):
                continue
            win_t, win_xyz = est.window(est_cfg.history)
            if not lstm.window_ready(win_t, e.t):
                continue
            k += 1
            if k % every:
                continue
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
    feats, tgt, _, _ = bounce_set(ex, flight_corr, cfg, horizon_s)
    return feats, tgt


def bounce_set(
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
