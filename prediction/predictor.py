"""The ball predictor: observations in, `BallPrediction` out (DESIGN.md "Prediction").

`Predictor.update(t, seq, xyz, cov)` feeds the filter (`estimator.BallEstimator`) and predicts:

- "physics": the filter's state rolled forward by the flight and bounce model;
- "hybrid": the same, with the dual LSTM's corrections: the flight network corrects the state the
  rollout starts from, the bounce network the first predicted bounce (the rollout restarts from
  the corrected rebound). Until the track spans the networks' window (`lstm.window_ready`, 93 ms of
  observations at any rate), and once the filter has seen the bounce, it is the physics prediction
  (`correct_after_bounce`: the flight network's correction after the bounce helped on its own
  training tracks and cost on held-out ones, at every frame rate tried);
- "lstm": the ablation network alone, future positions from the observation window.

The hitting plane is x = `hit_plane_x_m`; the prediction reports the first crossing of it while
moving toward the robot (-x).
"""

from __future__ import annotations

import hashlib
import json
import math
import threading
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
from numpy.typing import ArrayLike, NDArray

from prediction import lstm
from prediction.estimator import BallEstimator, Estimate, EstimatorConfig
from prediction.modes import MODES
from prediction.physics import PhysicsConfig, Rollout, rollout
from prediction.types import BallPrediction, BallState
from ttbot.config import check, check_range
from ttbot.errors import ConfigError
from ttbot.hermite import hermite

FloatArray = NDArray[np.float64]
WEIGHTS_DIR = Path(__file__).parent / "weights"
DEFAULT_WEIGHTS = WEIGHTS_DIR / "dual_lstm.pt"


@dataclass(frozen=True, kw_only=True)
class PredictorConfig:
    """Predictor settings.

    Attributes:
        mode: "physics", "lstm" or "hybrid".
        hit_plane_x_m: x of the hitting plane [m].
        horizon_s: how far ahead to predict [s].
        beyond_plane_m: the prediction ends once the ball is this far behind the hitting plane [m].
        rollout_dt_s: RK4 step and sample spacing of the predicted trajectory [s].
        correct_after_bounce: also correct the flight after the bounce (hybrid). Off: on the held-out
            launcher tracks the correction cost 8 mm at 300 ms after the bounce (150 Hz; 12-16 mm at
            75 and 50 Hz) where it gained 8 mm on the training tracks, and it was no better at 100
            and 200 ms.
        weights: state-dict file of the networks ("" = the shipped default).
        estimator: the filter's settings (its physics is the rollout's model too).
        lstm: the networks' shape.
    """

    mode: str = "hybrid"
    hit_plane_x_m: float = -1.6
    horizon_s: float = 0.8
    rollout_dt_s: float = 0.02
    beyond_plane_m: float = 0.6
    correct_after_bounce: bool = False
    weights: str = ""
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    lstm: lstm.LSTMConfig = field(default_factory=lstm.LSTMConfig)

    def __post_init__(self) -> None:
        check(self.mode in MODES, self, "mode", f"one of {MODES}", self.mode)
        check_range(self, "hit_plane_x_m", -3.5, 0.0)
        check_range(self, "horizon_s", 0.05, 3.0)
        check_range(self, "rollout_dt_s", 1e-3, 0.05)
        check_range(self, "beyond_plane_m", 0.0, 10.0)


def load_networks(path: str | Path = "", config: lstm.LSTMConfig | None = None) -> tuple[lstm.DualLSTM, str]:
    """The networks from `path` (default: the shipped weights) and their version (file hash)."""
    p = Path(path) if path else DEFAULT_WEIGHTS
    if not p.exists():
        raise ConfigError(f"{p}: no such weights file (train one with `ttbot train --out FILE`)")
    try:
        model = lstm.load(str(p), config)
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read weights file ({exc.strerror})") from exc
    digest = hashlib.sha256(p.read_bytes()).hexdigest()[:12]
    return model, f"dual-lstm-{digest}"


class Track:
    """One trajectory prediction: absolute times [s] (K,), positions [m] (K, 3), velocities [m/s] (K, 3),
    the first bounce (t [s], centre [m]; a serve's on the robot's half, `physics_track`) or NaN."""

    def __init__(
        self, times: FloatArray, pos: FloatArray, vel: FloatArray, bounce_t: float, bounce_pos: FloatArray
    ) -> None:
        self.times, self.pos, self.vel = times, pos, vel
        self.bounce_t, self.bounce_pos = bounce_t, bounce_pos

    def at(self, t: float) -> FloatArray:
        """Position at absolute time `t` [s] [m]: cubic Hermite interpolation (`ttbot.hermite`) of the
        samples' positions and velocities (exact to O(dt^4)); held at the ends."""
        ts = self.times
        if t <= ts[0]:
            return self.pos[0].copy()
        if t >= ts[-1]:
            return self.pos[-1].copy()
        j = int(np.searchsorted(ts, t, side="right")) - 1
        h = ts[j + 1] - ts[j]
        u = (t - ts[j]) / h
        return hermite(u, h, self.pos[j], self.vel[j], self.pos[j + 1], self.vel[j + 1])

    def crossing(self, x_plane: float) -> tuple[float, FloatArray]:
        """First crossing of x = x_plane moving toward -x: time [s] and centre [m], NaN if none."""
        x = self.pos[:, 0]
        idx = np.flatnonzero((x[:-1] > x_plane) & (x[1:] <= x_plane))
        if idx.size == 0:
            return float("nan"), np.full(3, np.nan)
        j = int(idx[0])
        t = float(self.times[j] + (x[j] - x_plane) / (x[j] - x[j + 1]) * (self.times[j + 1] - self.times[j]))
        for _ in range(2):  # Newton on the Hermite interpolant, with the sampled x velocity
            vx = float(np.interp(t, self.times, self.vel[:, 0]))
            if abs(vx) > 1e-6:
                t = min(max(t - (float(self.at(t)[0]) - x_plane) / vx, self.times[j]), self.times[j + 1])
        return t, self.at(t)


def physics_track(
    est: Estimate,
    horizon_s: float,
    cfg: PhysicsConfig,
    flight_corr: FloatArray | None = None,
    bounce_corr: FloatArray | None = None,
    first: Rollout | None = None,
    stop_below_x: float = -math.inf,
) -> Track:
    """Roll the (corrected) estimate forward, restarting the flight at its first table bounce.

    A ball that bounces first on the opponent's half while heading for the robot (a serve) flies on
    to its bounce on the robot's half, modelled too: the track's `bounce_t` and `bounce_pos` are
    then that second bounce's, the one a return is played after.

    The bounce instant appears twice in the samples: with the incoming and with the rebound
    velocity. `bounce_corr` (dt [s], dx, dy [m], dv [m/s] x3) moves the bounce and corrects the
    rebound velocity (zero: the physics model's own bounce). `first`: the rollout from the corrected
    state up to its bounce, if already computed. The rollout ends early once x < `stop_below_x` [m].
    """
    x = np.concatenate([est.pos, est.vel, est.spin])
    if flight_corr is not None:
        x = x + flight_corr
    r1 = first or rollout(
        x[0:3], x[3:6], x[6:9], duration_s=horizon_s, cfg=cfg, stop_at_bounce=True, stop_below_x=stop_below_x
    )
    tb = float(r1.bounce_t[0])
    if math.isnan(tb):
        return Track(est.t + r1.times, r1.pos[0], r1.vel[0], float("nan"), np.full(3, np.nan))
    bc = np.zeros(6) if bounce_corr is None else bounce_corr
    tb2 = min(max(tb + float(bc[0]), 1e-4), horizon_s)
    pb = r1.bounce_pos[0].copy()
    pb[0:2] += bc[1:3]
    vb = r1.bounce_vel_out[0] + bc[3:6]
    rest = max(horizon_s - tb2, cfg.dt_s)
    serve = pb[0] >= 0 and vb[0] < 0  # bounced on the opponent's half, heading for the robot's
    r2 = rollout(
        pb, vb, r1.bounce_spin_out[0], duration_s=rest, cfg=cfg, max_bounces=int(serve),
        stop_below_x=stop_below_x,
    )  # fmt: skip
    pre = r1.times < min(tb, tb2)
    times = np.concatenate([r1.times[pre], [tb2], tb2 + r2.times])
    pos = np.concatenate([r1.pos[0][pre], pb[None], r2.pos[0]])
    vel = np.concatenate([r1.vel[0][pre], r1.bounce_vel_in, r2.vel[0]])
    if serve:
        return Track(est.t + times, pos, vel, est.t + tb2 + float(r2.bounce_t[0]), r2.bounce_pos[0])
    return Track(est.t + times, pos, vel, est.t + tb2, pb)


def _run(net: lstm.CorrectionLSTM | None, feat: FloatArray) -> FloatArray:
    """One batch-1 network call on a feature window (callers hold `torch.inference_mode`)."""
    assert net is not None
    out = net.infer(torch.from_numpy(feat[None].astype(np.float32)))[0]
    return out.numpy().astype(np.float64)


@torch.inference_mode()
def pure_track(model: lstm.CorrectionLSTM | None, win_t: FloatArray, win_xyz: FloatArray, t: float) -> Track:
    """The ablation: positions from the network alone (velocities by finite differences)."""
    out = _run(model, lstm.pure_features(win_t, win_xyz, t))
    pos = np.concatenate([win_xyz[-1:], win_xyz[-1] + out.reshape(lstm.N_PURE, 3)])
    times = t + np.arange(lstm.N_PURE + 1, dtype=np.float64) * lstm.PURE_DT_S
    vel = np.asarray(np.gradient(pos, lstm.PURE_DT_S, axis=0), dtype=np.float64)
    z = pos[:, 2]
    up = np.flatnonzero((vel[:-1, 2] < 0) & (vel[1:, 2] >= 0) & (z[:-1] < 0.06))
    bt, bp = (float(times[up[0]]), pos[up[0]]) if up.size else (float("nan"), np.full(3, np.nan))
    return Track(times, pos, vel, bt, bp)


class Predictor:
    """Observations in, `BallPrediction` out; `mode` is "physics", "lstm" or "hybrid"."""

    def __init__(self, config: PredictorConfig | None = None, networks: lstm.DualLSTM | None = None) -> None:
        self.config = config or PredictorConfig()
        self.estimator = BallEstimator(self.config.estimator)
        self._phys = replace(self.config.estimator.physics, dt_s=self.config.rollout_dt_s)
        self.version = "physics-1"
        self.networks = networks
        if networks is None and self.config.mode != "physics":
            self.networks, self.version = load_networks(self.config.weights, self.config.lstm)
        elif networks is not None:
            self.version = "dual-lstm-inline"
        self._torch_threads_set: set[int] = set()
        self._one_torch_thread()
        if self.networks is not None:
            self.networks.eval()

    @property
    def mode(self) -> str:
        """The prediction mode."""
        return self.config.mode

    @property
    def counts(self) -> dict[str, int]:
        """What happened to the observations (see `BallEstimator.counts`)."""
        return dict(self.estimator.counts)

    def reset(self) -> None:
        """Forget the current track."""
        self.estimator.reset()

    def observe(self, t: float, xyz: ArrayLike, cov: ArrayLike | None = None) -> bool:
        """Feed one observation to the filter without predicting; True if it was used."""
        return self.estimator.update(t, xyz, cov)

    def _one_torch_thread(self) -> None:
        """One intra-op torch thread in the calling thread: two gave latency tails of hundreds of ms
        here. OpenMP's thread count is a per-thread setting, so this is done in every thread that
        predicts (a node runs the predictor in a thread of its own: without it, the LSTM took 30-50 ms
        beside OpenCV's threads)."""
        ident = threading.get_ident()
        if ident not in self._torch_threads_set:
            torch.set_num_threads(1)
            self._torch_threads_set.add(ident)

    def update(
        self, t: float, seq: int, xyz: ArrayLike, cov: ArrayLike | None = None
    ) -> BallPrediction | None:
        """Feed one observation (time [s], sequence number, centre [m], 3x3 covariance [m^2] or None)
        and predict; None while no track is established."""
        self._one_torch_thread()
        self.observe(t, xyz, cov)
        return self.predict(seq)

    @torch.inference_mode()
    def track(self, mode: str | None = None) -> Track | None:
        """The predicted trajectory from the current belief in `mode` (default: the configured one)."""
        mode = mode or self.config.mode
        est = self.estimator.estimate()
        if est is None or est.n_obs < self.config.estimator.init_points:
            return None
        cfg = self.config
        phys = self._phys
        stop = cfg.hit_plane_x_m - cfg.beyond_plane_m
        bounced = self.estimator.bounced
        after_bounce = mode == "hybrid" and bounced and not cfg.correct_after_bounce
        if mode == "physics" or self.networks is None or after_bounce:
            return physics_track(est, cfg.horizon_s, phys, stop_below_x=stop)
        win_t, win_xyz = self.estimator.window(self.estimator.config.history)
        if not lstm.window_ready(win_t, est.t):
            return physics_track(est, cfg.horizon_s, phys, stop_below_x=stop)
        if mode == "lstm":
            return pure_track(self.networks.pure, win_t, win_xyz, est.t)
        state = np.concatenate([est.pos, est.vel, est.spin])
        ff = lstm.flight_features(win_t, win_xyz, est.t, state, est.cov, bounced)
        fc = _run(self.networks.flight, ff)
        if bounced:
            return physics_track(est, cfg.horizon_s, phys, flight_corr=fc, stop_below_x=stop)
        x = state + fc
        r1 = rollout(
            x[0:3], x[3:6], x[6:9], duration_s=cfg.horizon_s, cfg=phys, stop_at_bounce=True, stop_below_x=stop
        )
        if math.isnan(float(r1.bounce_t[0])):
            return Track(est.t + r1.times, r1.pos[0], r1.vel[0], float("nan"), np.full(3, np.nan))
        bf = lstm.bounce_features(ff, float(r1.bounce_t[0]), r1.bounce_pos[0], r1.bounce_vel_out[0])
        bc = _run(self.networks.bounce, bf)
        return physics_track(
            est, cfg.horizon_s, phys, flight_corr=fc, bounce_corr=bc, first=r1, stop_below_x=stop
        )

    def predict(self, seq: int = 0, mode: str | None = None) -> BallPrediction | None:
        """The `BallPrediction` from the current belief (None without a track)."""
        tr = self.track(mode)
        est = self.estimator.estimate()
        if tr is None or est is None:
            return None
        ct, cp = tr.crossing(self.config.hit_plane_x_m)
        return BallPrediction(
            t=est.t,
            seq=seq,
            state=BallState(t=est.t, pos=est.pos, vel=est.vel, spin=est.spin),
            cov=est.cov,
            times=tr.times,
            samples=tr.pos,
            sample_vel=tr.vel,
            bounce_t=tr.bounce_t,
            bounce_pos=tr.bounce_pos,
            crossing_t=ct,
            crossing_pos=cp,
            model=mode or self.config.mode,
            version=self.version if (mode or self.config.mode) != "physics" else "physics-1",
        )


def card(path: str | Path) -> dict:
    """The JSON card next to a weights file (FILE.json), or {} if none."""
    p = Path(path).with_suffix(".json")
    return json.loads(p.read_text()) if p.exists() else {}
