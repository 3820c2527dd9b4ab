"""Effective states of a recorded track, the targets `prediction.real_flights` trains on.

At each sample of one side of the bounce, the velocity [m/s] and spin [rad/s] from which the
physics model, started at the smoothed centre, best flies the next `EFFECTIVE_HORIZON_S` of the
same side (`effective_states`): Gauss-Newton on 6 parameters per sample, with priors of
`EFFECTIVE_PRIOR` around the smoothed velocity and the measured or modelled spin, by
Levenberg-Marquardt with a damping per sample. The rebound velocity after a recorded bounce is
effective too (`effective_rebound`). Why the targets are effective rather than measured: the module
doc of `prediction.real_flights`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from prediction.physics import DEFAULT, PhysicsConfig, rollout
from prediction.track_fits import Bounce

FloatArray = NDArray[np.float64]
EFFECTIVE_HORIZON_S = 0.3  # the effective state flies the next this much of the segment [s]
EFFECTIVE_DT_S = 0.005  # its RK4 step [s]
EFFECTIVE_PRIOR = (0.002, 0.5, 150.0)  # position noise [m], velocity [m/s] and spin [rad/s] priors
STEP_EPS = np.array([1e-3] * 3 + [0.5] * 3)  # the finite differences' steps [m/s] and [rad/s]


def effective_states(
    times: FloatArray,
    target: FloatArray,
    seg: NDArray[np.int64],
    p0: FloatArray,
    v0: FloatArray,
    w0: FloatArray,
    cfg: PhysicsConfig = DEFAULT,
    horizon_s: float = EFFECTIVE_HORIZON_S,
    iterations: int = 6,
) -> tuple[FloatArray, FloatArray]:
    """The velocity [m/s] and spin [rad/s] (n, 3) at each sample of a segment (indices `seg`) from which
    the physics model, started at the fitted centre `p0[i]`, best flies the segment's next
    `horizon_s` of centres `target` [m]: Gauss-Newton on 6 parameters per sample with priors of
    `EFFECTIVE_PRIOR` around the fitted velocity `v0` and the spin `w0` (which decide where the
    remaining samples do not: near the segment's end the spin hardly shows), by Levenberg-Marquardt
    (a step is kept only where it lowers the cost). Free flight, no bounce.
    """
    n = len(seg)
    v, w = v0[seg].copy(), w0[seg].copy()
    if n == 0:
        return v, w
    theta0 = np.concatenate([v0[seg], w0[seg]], axis=1)
    fit = _Fit.of(times[seg], target[seg], p0[seg], theta0, replace(cfg, dt_s=EFFECTIVE_DT_S), horizon_s)
    if fit is None:
        return v, w
    theta = fit.theta0.copy()
    lam = np.full(n, 1e-3)
    for _ in range(iterations):  # Levenberg-Marquardt, a damping per sample
        theta, lam = fit.step(theta, lam)
    v, w = theta[:, 0:3], theta[:, 3:6]
    return v, w


@dataclass(frozen=True)
class _Fit:
    """The least-squares problem of `effective_states` for the n samples of one segment.

    Attributes:
        start: the fitted centres the model starts from [m] (n, 3).
        tau: the times of each sample's future samples within the horizon after it [s] (n, m).
        mask: which of those m slots hold a sample (n, m). y: their target centres [m] (n, m, 3).
        theta0: the priors' centres, velocity [m/s] and spin [rad/s] (n, 6).
        cfg: the physics model, RK4 step `EFFECTIVE_DT_S`. duration: the rollouts' length [s].
    """

    start: FloatArray
    tau: FloatArray
    mask: NDArray[np.bool_]
    y: FloatArray
    theta0: FloatArray
    cfg: PhysicsConfig
    duration: float

    @staticmethod
    def of(
        ts: FloatArray,
        target: FloatArray,
        start: FloatArray,
        theta0: FloatArray,
        cfg: PhysicsConfig,
        horizon_s: float,
    ) -> _Fit | None:
        """The problem for samples at times `ts` [s] (n,) with target centres `target` [m] (n, 3), the
        model started at `start` [m] (n, 3) from the priors' centres `theta0` (n, 6) and flown by
        `cfg`, over the next `horizon_s` [s]; None where no sample has a later one."""
        n = len(ts)
        dt = EFFECTIVE_DT_S
        fut = [np.flatnonzero((ts > ts[j]) & (ts <= ts[j] + horizon_s)) for j in range(n)]
        m = max((len(f) for f in fut), default=0)
        if m == 0:
            return None
        tau = np.zeros((n, m))
        mask = np.zeros((n, m), dtype=bool)
        y = np.zeros((n, m, 3))
        for j, f in enumerate(fut):
            tau[j, : len(f)] = ts[f] - ts[j]
            mask[j, : len(f)] = True
            y[j, : len(f)] = target[f]
        duration = float(tau.max()) + 2 * dt
        return _Fit(start, tau, mask, y, theta0, cfg, duration)

    def positions(self, vv: FloatArray, ww: FloatArray) -> FloatArray:
        """The model's centres [m] (rows, m, 3) at the future samples' times, flown from `start` with
        velocities `vv` and spins `ww` (rows, 3), rows a whole number of copies of the n samples."""
        n, dt = len(self.start), EFFECTIVE_DT_S
        copies = len(vv) // n
        r = rollout(
            np.tile(self.start, (copies, 1)), vv, ww, duration_s=self.duration, cfg=self.cfg, bounces=False
        )
        u = np.tile(self.tau, (copies, 1)) / dt
        k = np.minimum(u.astype(int), r.times.size - 2)
        fr = (u - k)[..., None]
        rows = np.arange(len(vv))[:, None]
        return r.pos[rows, k] * (1 - fr) + r.pos[rows, k + 1] * fr  # (rows, m, 3)

    def cost(self, pos: FloatArray, theta: FloatArray) -> FloatArray:
        """Each sample's cost [-] (n,): its squared position residuals in units of the position noise,
        plus its parameters' squared distance from the priors' centres in units of the priors."""
        sig_p, sig_v, sig_w = EFFECTIVE_PRIOR
        prior_sd = np.array([sig_v] * 3 + [sig_w] * 3)
        r = np.where(self.mask[..., None], pos - self.y, 0.0) / sig_p
        return np.asarray(np.sum(r**2, axis=(1, 2)) + np.sum(((theta - self.theta0) / prior_sd) ** 2, axis=1))

    def step(self, theta: FloatArray, lam: FloatArray) -> tuple[FloatArray, FloatArray]:
        """One Levenberg-Marquardt step of each sample's parameters `theta` (n, 6) with its damping
        `lam` (n,) (Jacobian by forward differences of `STEP_EPS`): the step is kept where it lowers
        the cost, and the damping divided by 3 there, multiplied by 10 elsewhere."""
        sig_p, sig_v, sig_w = EFFECTIVE_PRIOR
        prior_sd = np.array([sig_v] * 3 + [sig_w] * 3)
        eps, mask, y = STEP_EPS, self.mask, self.y
        n, m = self.tau.shape
        batch = np.repeat(theta[None], 7, axis=0)  # (7, n, 6): base, then each parameter nudged
        for q in range(6):
            batch[q + 1, :, q] += eps[q]
        flat = batch.reshape(-1, 6)
        pos = self.positions(flat[:, 0:3], flat[:, 3:6]).reshape(7, n, m, 3)
        c0 = self.cost(pos[0], theta)
        r0 = np.where(mask[..., None], pos[0] - y, 0.0).reshape(n, -1) / sig_p
        diff = np.where(mask[None, ..., None], pos[1:] - pos[0][None], 0.0).reshape(6, n, -1)
        jac = np.moveaxis(diff / (sig_p * eps[:, None, None]), 0, 2)  # (n, 3m, 6)
        h = np.einsum("nki,nkj->nij", jac, jac) + np.diag(1.0 / prior_sd**2)[None]
        g = np.einsum("nki,nk->ni", jac, r0) + (theta - self.theta0) / prior_sd**2
        damped = h + lam[:, None, None] * np.eye(6)[None] * np.diagonal(h, axis1=1, axis2=2)[:, None, :]
        cand = theta - np.linalg.solve(damped, g[..., None])[..., 0]
        c1 = self.cost(self.positions(cand[:, 0:3], cand[:, 3:6]), cand)
        better = c1 < c0
        return np.where(better[:, None], cand, theta), np.where(better, lam / 3.0, lam * 10.0)


def effective_rebound(
    b: Bounce,
    times: FloatArray,
    centres: FloatArray,
    vel: FloatArray,
    w_out: FloatArray,
    post: NDArray[np.int64],
    cfg: PhysicsConfig = DEFAULT,
) -> FloatArray:
    """The effective rebound velocity [m/s] (3,) of a recorded bounce `b`: the one from which the
    model, restarted at the contact (centre at z = ball radius, as the predictor restarts it) with
    the modelled spin `w_out` [rad/s] (1, 3), best flies the fitted `centres` [m] of the samples
    `post` after it (`effective_states`, its prior around the rising parabola's velocity and the
    fitted velocities `vel` [m/s])."""
    contact = np.array([b.pos[0], b.pos[1], cfg.ball_radius_m])
    tc = np.concatenate([[b.t], times[post]])
    pc = np.concatenate([contact[None], centres[post]])
    vc = np.concatenate([b.vel_out[None], vel[post]])
    wc = np.repeat(w_out, len(tc), axis=0)
    ev, _ = effective_states(tc, pc, np.arange(len(tc)), pc, vc, wc, cfg)
    return ev[0]
