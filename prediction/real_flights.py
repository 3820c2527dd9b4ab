"""Recorded ball tracks as training flights for the dual LSTM (`ttbot train --tracks FILE`).

`flight(track)` turns a `prediction.track_eval.RecordedTrack` (stamps t, centres pos, measured spin)
into a `RealFlight`, an object with the fields `prediction.train.extract` reads from a simulated
`sim.dataset.Trajectory`, so that the networks learn the physics model's bias on real balls:

- obs_t / obs_xyz: the raw stamps and positions, what the predictor sees at run time (the stamps
  jitter by milliseconds, the filter has to live with it);
- times: the evenly spaced frame times the stamps stand for (`identify_data.regular_times`), the time
  axis of every "true" quantity below;
- bounce_t / bounce_pos: the recorded first bounce. Parabolas (quadratic in time, per axis) are
  fitted to `BOUNCE_FIT` samples on each side of the lowest sample (`identify_data.first_bounce_index`,
  itself left out); the contact is where the two parabolas' heights meet between the samples next to
  it, and its centre the mean of the two parabolas there. The meeting point is used rather than the
  crossing of z = ball radius because the recorded table height is uncertain by millimetres per
  track (the source's heights were shifted by a median; the lowest samples scatter around +20 mm):
  where the falling and the rising ball meet is the contact whatever the height offset. Where the
  parabolas do not meet between the two samples the crossing of z = radius by the falling one is
  taken (and failing that the lowest sample's time). `rebound_vel` is the rising parabola's
  velocity at the contact.
- usable part: a track ends before the ball turns toward +x (hit back: `REVERSAL_M`), before a gap in
  the stamps longer than `MAX_GAP_S` and before the lowest sample of a second bounce (`usable_end`).
- pos: the recorded positions. smooth_pos / vel_smooth: local quadratic least-squares fits over
  `HALF_WINDOW` samples on each side (on the frame times, never across the bounce: each side is
  fitted from its own samples, one-sided near the contact and at the ends; samples more than
  `OUTLIER_M` from the fit of their neighbours, the rig's glitches, left out). Over +-40 ms a
  quadratic is exact to < 0.1 mm for a ball (the jerk of drag and lift is ~10 m/s^3) and it
  averages the rig's noise.
- true_pos(t): that fit's quadratic of the nearest sample on the same side of the bounce, evaluated
  at t on the frame-time axis; beyond the recording, the physics model flown from the last fitted
  state (only the LSTM-only ablation's 0.8 s targets reach there).
- vel / spin (`target="effective"`, the default): the effective state, see below. With
  `target="measured"`: vel_smooth, and the measured spin before the bounce (one vector per track),
  after it the identified bounce model (`physics.bounce`) applied to the measured spin and the
  falling parabola's velocity at the contact. Tracks without a measured spin are not usable
  (`flight` returns None).
- hit_t: the first crossing of the predictor's hitting plane (x = -1.6 m) by the fitted positions,
  else the end of the usable track: examples are taken up to there, as the predictor is used.

What "true state - filter state", the flight network's target, means on a real track. The position
is the smoothed recorded centre at the query's stamp, read on the frame-time axis: stamp jitter
averages out there (`regular_times` is the least-squares line through the stamps), and the scoring
(`track_eval.score`) reads its truth at stamp + lead, so in expectation the ball's position at real
time stamp + lead is what should be predicted. Velocity and spin are known only as estimates, and
the measured one is the wrong target: measured here, flying the measured spin and the smoothed
velocity through the identified model predicts the validation tracks worse than the filter's own
state does (median 105 mm against 71 mm at 300 ms before the bounce): the model's drag and lift
are biased on these balls (the fitted accelerations exceed the model's by ~1.2 m/s^2 along x) and
the filter's spin is an effective one that absorbs part of it. What the predictor needs from the
flight network is the state from which the physics model flies where the ball went. So the targets
are effective: at each sample, the velocity and spin from which the model, started at the smoothed
centre, best flies the next `EFFECTIVE_HORIZON_S` of the same side of the bounce
(`effective_states`, priors of `EFFECTIVE_PRIOR` around the smoothed velocity and the measured or
modelled spin); flown from them the validation tracks come out at 3 / 8 / 22 mm at 100 / 200 / 300
ms before the bounce. The effective spin is not the physical spin (it carries the lift and drag
errors), which is why it is not called measured. `prediction.train` goes one step further for the
flight network and trains it in position space (`train.lead_targets`: the same future positions,
the correction judged by where it makes the model fly, not by a state); the effective states then
set its output scale and its reported validation loss. For the bounce network the rebound
velocity is effective too: the one from which the model, restarted at the recorded contact (centre
at z = ball radius, as the predictor restarts it), best flies the next 0.3 s after the bounce.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from prediction import identify, identify_data
from prediction.physics import DEFAULT, PhysicsConfig, bounce, rollout
from prediction.track_eval import RecordedTrack

FloatArray = NDArray[np.float64]
HALF_WINDOW = 6  # samples each side of the local quadratic fits [-]
BOUNCE_FIT = 6  # samples each side of the lowest one for the bounce parabolas [-]
HIT_PLANE_X_M = -1.6  # the predictor's hitting plane (`PredictorConfig.hit_plane_x_m`) [m]
EXTEND_S = 1.0  # physics extension of the truth beyond the recording [s]
OUTLIER_M = 0.006  # a sample this far from its local fit is left out of the fits [m]
MAX_JITTER_S = 0.008  # stamps farther than this from the frame times: keep the stamps [s]
EFFECTIVE_HORIZON_S = 0.3  # the effective state flies the next this much of the segment [s]
EFFECTIVE_DT_S = 0.005  # its RK4 step [s]
EFFECTIVE_PRIOR = (0.002, 0.5, 150.0)  # position noise [m], velocity [m/s] and spin [rad/s] priors
TARGETS = ("effective", "measured")
MAX_GAP_S = 0.05  # a longer gap between stamps ends the usable track [s]
REVERSAL_M = 0.003  # a step this far toward +x ends the usable track (the ball was hit) [m]


@dataclass(frozen=True, eq=False)
class RealFlight:
    """A recorded track in the shape of `sim.dataset.Trajectory` (see the module doc).

    Attributes:
        times: frame times [s] (K,). pos: recorded centres [m] (K, 3). vel: fitted velocities [m/s]
        (K, 3). spin: spin [rad/s] (K, 3) (measured before the bounce, modelled after it).
        bounce_t: the first bounce [s] on the frame-time axis (NaN if none). bounce_pos: its centre [m].
        rebound_vel: the velocity just after it [m/s] (NaN if none).
        hit_t: the end of the examples [s]. obs_t / obs_xyz: the raw stamps [s] and positions [m].
        smooth_pos: the fitted centres [m] (K, 3); acc: the fitted accelerations [m/s^2] (K, 3).
        name: the track's key (`line N`, as `ttbot identify` names it).
    """

    times: FloatArray
    pos: FloatArray
    vel: FloatArray
    spin: FloatArray
    bounce_t: float
    bounce_pos: FloatArray
    rebound_vel: FloatArray
    hit_t: float
    obs_t: FloatArray
    obs_xyz: FloatArray
    smooth_pos: FloatArray
    vel_smooth: FloatArray
    acc: FloatArray
    ext_t: FloatArray
    ext_pos: FloatArray
    name: str = ""

    def true_pos(self, t: float) -> FloatArray:
        """The ball's centre at time `t` [s] [m] (3,): the nearest sample's local quadratic on the same
        side of the bounce; past the end, the physics extension; before the start, the first quadratic."""
        ts = self.times
        if t > ts[-1]:
            return np.array([np.interp(t, self.ext_t, self.ext_pos[:, k]) for k in range(3)])
        pre = math.isnan(self.bounce_t) or t < self.bounce_t
        side = (ts < self.bounce_t) if not math.isnan(self.bounce_t) else np.ones(ts.size, dtype=bool)
        cand = np.flatnonzero(side if pre else ~side)
        if cand.size == 0:
            cand = np.arange(ts.size)
        i = int(cand[np.argmin(np.abs(ts[cand] - t))])
        d = t - ts[i]
        return np.asarray(self.smooth_pos[i] + self.vel[i] * d + 0.5 * self.acc[i] * d * d, dtype=np.float64)


def _quad(t: FloatArray, y: FloatArray, t0: float) -> FloatArray:
    """Least-squares quadratic in (t - t0) through y (n, 3): coefficients (3, 3) rows c0, c1, c2."""
    d = t - t0
    deg = min(2, len(t) - 1)
    a = np.stack([d**k for k in range(deg + 1)], axis=1)
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    out = np.zeros((3, y.shape[1]))
    out[: deg + 1] = coef
    return out


def local_fits(
    times: FloatArray,
    pos: FloatArray,
    segments: Sequence[NDArray[np.int64]],
    half: int = HALF_WINDOW,
    outlier_m: float = OUTLIER_M,
) -> tuple[FloatArray, FloatArray, FloatArray, NDArray[np.bool_]]:
    """Fitted centres [m], velocities [m/s], accelerations [m/s^2] (K, 3) and an inlier mask (K,).

    Each sample's quadratic goes through the 2 `half` + 1 inliers nearest it within its own segment
    (indices), one-sided at the segment's ends. A sample farther than `outlier_m` from the fit of
    its neighbours (itself left out) is an outlier (the rig's glitches: a mismatched stereo pair, a
    frame given the wrong stamp) and is left out of the fits (two passes); it keeps fitted values.
    """
    k = len(times)
    inl = np.ones(k, dtype=bool)

    def fits(leave_out: bool) -> tuple[FloatArray, FloatArray, FloatArray]:
        p, v, a = np.zeros((k, 3)), np.zeros((k, 3)), np.zeros((k, 3))
        for seg in segments:
            good = seg[inl[seg]]
            if len(good) < 4:
                good = seg
            for i in seg:
                pool = good[good != i] if leave_out else good
                n = len(pool)
                w = min(2 * half + 1, n)
                j = int(np.searchsorted(pool, i))
                lo = min(max(j - half, 0), n - w)
                idx = pool[lo : lo + w]
                c = _quad(times[idx], pos[idx], times[i])
                p[i], v[i], a[i] = c[0], c[1], 2.0 * c[2]
        return p, v, a

    for _ in range(2):
        loo, _, _ = fits(leave_out=True)
        inl = np.linalg.norm(pos - loo, axis=1) <= outlier_m
    p, v, a = fits(leave_out=False)
    return p, v, a, inl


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
    ts = times[seg]
    dt = EFFECTIVE_DT_S
    fut = [np.flatnonzero((ts > ts[j]) & (ts <= ts[j] + horizon_s)) for j in range(n)]
    m = max((len(f) for f in fut), default=0)
    if m == 0:
        return v, w
    tau = np.zeros((n, m))
    mask = np.zeros((n, m), dtype=bool)
    y = np.zeros((n, m, 3))
    for j, f in enumerate(fut):
        tau[j, : len(f)] = ts[f] - ts[j]
        mask[j, : len(f)] = True
        y[j, : len(f)] = target[seg[f]]
    duration = float(tau.max()) + 2 * dt
    sig_p, sig_v, sig_w = EFFECTIVE_PRIOR
    eps = np.array([1e-3] * 3 + [0.5] * 3)
    fcfg = replace(cfg, dt_s=dt)
    start = p0[seg]

    def positions(vv: FloatArray, ww: FloatArray) -> FloatArray:
        copies = len(vv) // n
        r = rollout(np.tile(start, (copies, 1)), vv, ww, duration_s=duration, cfg=fcfg, bounces=False)
        u = np.tile(tau, (copies, 1)) / dt
        k = np.minimum(u.astype(int), r.times.size - 2)
        fr = (u - k)[..., None]
        rows = np.arange(len(vv))[:, None]
        return r.pos[rows, k] * (1 - fr) + r.pos[rows, k + 1] * fr  # (rows, m, 3)

    prior_sd = np.array([sig_v] * 3 + [sig_w] * 3)
    theta0 = np.concatenate([v0[seg], w0[seg]], axis=1)

    def cost(pos: FloatArray, theta: FloatArray) -> FloatArray:
        r = np.where(mask[..., None], pos - y, 0.0) / sig_p
        return np.asarray(np.sum(r**2, axis=(1, 2)) + np.sum(((theta - theta0) / prior_sd) ** 2, axis=1))

    theta = theta0.copy()
    lam = np.full(n, 1e-3)
    for _ in range(iterations):  # Levenberg-Marquardt, a damping per sample
        batch = np.repeat(theta[None], 7, axis=0)  # (7, n, 6): base, then each parameter nudged
        for q in range(6):
            batch[q + 1, :, q] += eps[q]
        flat = batch.reshape(-1, 6)
        pos = positions(flat[:, 0:3], flat[:, 3:6]).reshape(7, n, m, 3)
        c0 = cost(pos[0], theta)
        r0 = np.where(mask[..., None], pos[0] - y, 0.0).reshape(n, -1) / sig_p
        diff = np.where(mask[None, ..., None], pos[1:] - pos[0][None], 0.0).reshape(6, n, -1)
        jac = np.moveaxis(diff / (sig_p * eps[:, None, None]), 0, 2)  # (n, 3m, 6)
        h = np.einsum("nki,nkj->nij", jac, jac) + np.diag(1.0 / prior_sd**2)[None]
        g = np.einsum("nki,nk->ni", jac, r0) + (theta - theta0) / prior_sd**2
        damped = h + lam[:, None, None] * np.eye(6)[None] * np.diagonal(h, axis1=1, axis2=2)[:, None, :]
        cand = theta - np.linalg.solve(damped, g[..., None])[..., 0]
        c1 = cost(positions(cand[:, 0:3], cand[:, 3:6]), cand)
        better = c1 < c0
        theta = np.where(better[:, None], cand, theta)
        lam = np.where(better, lam / 3.0, lam * 10.0)
    v, w = theta[:, 0:3], theta[:, 3:6]
    return v, w


def _roots_between(c: FloatArray, lo: float, hi: float) -> list[float]:
    """Real roots of c0 + c1 d + c2 d^2 with lo <= d <= hi."""
    c0, c1, c2 = (float(x) for x in c)
    if abs(c2) < 1e-12:
        roots = [-c0 / c1] if abs(c1) > 1e-12 else []
    else:
        disc = c1 * c1 - 4 * c2 * c0
        roots = [] if disc < 0 else [(-c1 + s * math.sqrt(disc)) / (2 * c2) for s in (1.0, -1.0)]
    return sorted(r for r in roots if lo - 1e-9 <= r <= hi + 1e-9)


@dataclass(frozen=True)
class Bounce:
    """A recorded bounce: time [s], centre [m], velocity just before and after it [m/s]."""

    t: float
    pos: FloatArray
    vel_in: FloatArray
    vel_out: FloatArray


def recorded_bounce(
    times: FloatArray,
    pos: FloatArray,
    radius_m: float = DEFAULT.ball_radius_m,
    n_fit: int = BOUNCE_FIT,
    inliers: NDArray[np.bool_] | None = None,
) -> Bounce | None:
    """The first bounce of a track on frame times `times` (module doc), or None without one (or with
    fewer than 3 samples, of the `inliers` if given, on either side of its lowest sample)."""
    j = identify_data.first_bounce_index(pos)
    if j is None:
        return None
    ok = np.flatnonzero(np.ones(len(times), dtype=bool) if inliers is None else inliers)
    pre, post = ok[ok < j][-n_fit:], ok[ok > j][:n_fit]
    if len(pre) < 3 or len(post) < 3:
        return None
    t0 = float(times[j])
    cp, cq = _quad(times[pre], pos[pre], t0), _quad(times[post], pos[post], t0)
    lo, hi = float(times[j - 1]) - t0, float(times[j + 1]) - t0
    meet = _roots_between(cp[:, 2] - cq[:, 2], lo, hi)
    if meet:
        d = min(meet, key=abs)
    else:
        down = cp[:, 2].copy()
        down[0] -= radius_m
        cross = _roots_between(down, lo, hi)
        d = min(cross, key=abs) if cross else 0.0

    def at(c: FloatArray) -> tuple[FloatArray, FloatArray]:
        return c[0] + c[1] * d + c[2] * d * d, c[1] + 2 * c[2] * d

    p1, v1 = at(cp)
    p2, v2 = at(cq)
    return Bounce(t0 + d, 0.5 * (p1 + p2), v1, v2)


def usable_end(pos: FloatArray, t: FloatArray | None = None) -> int:
    """How many samples of a track are one flight with at most one table bounce [-]: it ends before the
    first step toward +x (the ball was hit back, by a racket or a backstop), before a gap in the stamps
    `t` [s] longer than `MAX_GAP_S` and before the lowest sample of a second bounce."""
    end = len(pos)
    back = np.flatnonzero(np.diff(pos[:, 0]) > REVERSAL_M)
    if back.size:
        end = int(back[0]) + 1
    if t is not None:
        gap = np.flatnonzero(np.diff(t[:end]) > MAX_GAP_S)
        if gap.size:
            end = int(gap[0]) + 1
    j = identify_data.first_bounce_index(pos[:end])
    if j is not None:
        k = identify_data.first_bounce_index(pos[j + 2 : end])
        if k is not None:
            end = j + 2 + k
    return end


def flight(
    track: RecordedTrack,
    cfg: PhysicsConfig = DEFAULT,
    hit_plane_x_m: float = HIT_PLANE_X_M,
    target: str = "effective",
) -> RealFlight | None:
    """The `RealFlight` of a recorded track (module doc); None without a measured spin or with fewer
    than 2 `HALF_WINDOW` + 1 samples. `target`: "effective" (velocity, spin and rebound velocity the
    physics model needs, `effective_states`) or "measured" (the fitted velocity, the measured spin)."""
    if target not in TARGETS:
        raise ValueError(f"target must be one of {TARGETS}, got {target!r}")
    if track.spin is None or len(track.t) < 2 * HALF_WINDOW + 1:
        return None
    t_obs, pos = np.array(track.t, dtype=np.float64), np.array(track.pos, dtype=np.float64)
    end = usable_end(pos, t_obs)
    t_obs, pos = t_obs[:end], pos[:end]
    if len(t_obs) < 2 * HALF_WINDOW + 1:
        return None
    times = identify_data.regular_times(t_obs)
    if np.max(np.abs(times - t_obs)) > MAX_JITTER_S:  # the frame assignment failed (long drop-outs)
        times = t_obs.copy()
    idx = np.arange(len(times))
    inl: NDArray[np.bool_] | None = None
    for _ in range(2):  # the bounce from all samples, then from the inliers of the fits it splits
        b = recorded_bounce(times, pos, cfg.ball_radius_m, inliers=inl)
        segments = [idx] if b is None else [idx[times < b.t], idx[times >= b.t]]
        sp, vel, acc, inl = local_fits(times, pos, [s for s in segments if len(s)])
    w_meas = np.array(track.spin, dtype=np.float64)
    spin = np.repeat(w_meas[None], len(times), axis=0)
    if b is None:
        bounce_t, bounce_pos, rebound = math.nan, np.full(3, np.nan), np.full(3, np.nan)
    else:
        bounce_t, bounce_pos, rebound = b.t, b.pos, b.vel_out
        _, w_out = bounce(b.vel_in[None], w_meas[None], cfg)
        spin[times >= b.t] = w_out[0]
    vel_smooth = vel.copy()
    if target == "effective":
        for seg in segments:
            vel[seg], spin[seg] = effective_states(times, sp, seg, sp, vel_smooth, spin, cfg)
        if b is not None and len(segments[1]):
            post = segments[1]
            contact = np.array([b.pos[0], b.pos[1], cfg.ball_radius_m])
            tc = np.concatenate([[b.t], times[post]])
            pc = np.concatenate([contact[None], sp[post]])
            vc = np.concatenate([b.vel_out[None], vel_smooth[post]])
            wc = np.repeat(w_out, len(tc), axis=0)
            ev, _ = effective_states(tc, pc, np.arange(len(tc)), pc, vc, wc, cfg)
            rebound = ev[0]
    x = sp[:, 0]
    cross = np.flatnonzero((x[:-1] > hit_plane_x_m) & (x[1:] <= hit_plane_x_m))
    if cross.size:
        c = int(cross[0])
        hit_t = float(times[c] + (x[c] - hit_plane_x_m) / (x[c] - x[c + 1]) * (times[c + 1] - times[c]))
    else:
        hit_t = float(times[-1])
    ext = rollout(
        sp[-1], vel[-1], spin[-1], duration_s=EXTEND_S, cfg=cfg, max_bounces=0 if b is not None else 1
    )
    return RealFlight(
        times=times,
        pos=pos,
        vel=vel,
        spin=spin,
        bounce_t=bounce_t,
        bounce_pos=bounce_pos,
        rebound_vel=rebound,
        hit_t=hit_t,
        obs_t=t_obs,
        obs_xyz=pos,
        smooth_pos=sp,
        vel_smooth=vel_smooth,
        acc=acc,
        ext_t=times[-1] + ext.times,
        ext_pos=ext.pos[0],
        name=f"line {track.source_line}",
    )


def flights(tracks: Sequence[RecordedTrack], cfg: PhysicsConfig = DEFAULT) -> list[RealFlight]:
    """The usable `RealFlight`s of `tracks`, in order."""
    return [f for tr in tracks if (f := flight(tr, cfg)) is not None]


def mirrored(track: RecordedTrack) -> RecordedTrack:
    """The track mirrored in the plane y = 0 (y -> -y; the spin, an axial vector, -> (-wx, wy, -wz)):
    as physical a flight as the original (the model and the table are symmetric), to double a small
    training set. Never for validation tracks."""
    pos = np.array(track.pos)
    pos[:, 1] *= -1.0
    spin = None if track.spin is None else np.array(track.spin) * np.array([-1.0, 1.0, -1.0])
    return RecordedTrack(t=track.t, pos=pos, spin=spin, source_line=track.source_line)


def validation_mask(tracks: Sequence[RecordedTrack]) -> NDArray[np.bool_]:
    """True for the validation tracks: the split `ttbot identify` makes of the same file (a fifth by
    hash of `line N`), so that validation tracks were seen neither by the identification nor here."""
    return identify.split([f"line {tr.source_line}" for tr in tracks])
