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

Where the pieces live: the track's usable part, its recorded bounce and local fits in
`prediction.track_fits`, the effective states in `prediction.effective_state`; here the
`RealFlight` assembled from them (`flight`), the tracks mirrored (`mirrored`) and split
(`validation_mask`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from prediction import identify, identify_data
from prediction.effective_state import effective_rebound, effective_states
from prediction.physics import DEFAULT, PhysicsConfig, bounce, rollout
from prediction.track_eval import RecordedTrack
from prediction.track_fits import HALF_WINDOW, Bounce, local_fits, recorded_bounce, usable_end

FloatArray = NDArray[np.float64]
HIT_PLANE_X_M = -1.6  # the predictor's hitting plane (`PredictorConfig.hit_plane_x_m`) [m]
EXTEND_S = 1.0  # physics extension of the truth beyond the recording [s]
MAX_JITTER_S = 0.008  # stamps farther than this from the frame times: keep the stamps [s]
TARGETS = ("effective", "measured")
THINNED = (2, 3)  # the training flights are also seen at a half and a third of their frame rate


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
    usable = _usable(track)
    if usable is None:
        return None
    t_obs, pos = usable
    times = _frame_times(t_obs)
    b, segments, sp, vel, acc = _smoothed(times, pos, cfg.ball_radius_m)
    spin, w_out = _spins(times, np.array(track.spin, dtype=np.float64), b, cfg)
    rebound = np.full(3, np.nan) if b is None else b.vel_out
    vel_smooth = vel.copy()
    if target == "effective":
        for seg in segments:
            vel[seg], spin[seg] = effective_states(times, sp, seg, sp, vel_smooth, spin, cfg)
        if b is not None and w_out is not None and len(segments[1]):
            rebound = effective_rebound(b, times, sp, vel_smooth, w_out, segments[1], cfg)
    ext = rollout(
        sp[-1], vel[-1], spin[-1], duration_s=EXTEND_S, cfg=cfg, max_bounces=0 if b is not None else 1
    )
    return RealFlight(
        times=times,
        pos=pos,
        vel=vel,
        spin=spin,
        bounce_t=math.nan if b is None else b.t,
        bounce_pos=np.full(3, np.nan) if b is None else b.pos,
        rebound_vel=rebound,
        hit_t=_hit_time(times, sp[:, 0], hit_plane_x_m),
        obs_t=t_obs,
        obs_xyz=pos,
        smooth_pos=sp,
        vel_smooth=vel_smooth,
        acc=acc,
        ext_t=times[-1] + ext.times,
        ext_pos=ext.pos[0],
        name=f"line {track.source_line}",
    )


def _usable(track: RecordedTrack) -> tuple[FloatArray, FloatArray] | None:
    """The stamps [s] (K,) and centres [m] (K, 3) of a track's usable part (`usable_end`); None without
    a measured spin or with fewer than 2 `HALF_WINDOW` + 1 samples, before or after the cut."""
    if track.spin is None or len(track.t) < 2 * HALF_WINDOW + 1:
        return None
    t_obs, pos = np.array(track.t, dtype=np.float64), np.array(track.pos, dtype=np.float64)
    end = usable_end(pos, t_obs)
    t_obs, pos = t_obs[:end], pos[:end]
    if len(t_obs) < 2 * HALF_WINDOW + 1:
        return None
    return t_obs, pos


def _frame_times(t_obs: FloatArray) -> FloatArray:
    """The frame times [s] the stamps `t_obs` stand for (`identify_data.regular_times`); the stamps
    themselves where that puts one farther than `MAX_JITTER_S` from its frame."""
    times = identify_data.regular_times(t_obs)
    if np.max(np.abs(times - t_obs)) > MAX_JITTER_S:  # the frame assignment failed (long drop-outs)
        times = t_obs.copy()
    return times


def _smoothed(
    times: FloatArray, pos: FloatArray, radius_m: float
) -> tuple[Bounce | None, list[NDArray[np.int64]], FloatArray, FloatArray, FloatArray]:
    """The recorded bounce (None: none), the samples (indices) before and after it, and the local fits'
    centres [m], velocities [m/s] and accelerations [m/s^2] (K, 3) within each side: the bounce from
    all samples, then again from the inliers of the fits it splits."""
    idx = np.arange(len(times))
    inl: NDArray[np.bool_] | None = None
    for _ in range(2):
        b = recorded_bounce(times, pos, radius_m, inliers=inl)
        segments = [idx] if b is None else [idx[times < b.t], idx[times >= b.t]]
        sp, vel, acc, inl = local_fits(times, pos, [s for s in segments if len(s)])
    return b, segments, sp, vel, acc


def _spins(
    times: FloatArray, w_meas: FloatArray, b: Bounce | None, cfg: PhysicsConfig
) -> tuple[FloatArray, FloatArray | None]:
    """The spin [rad/s] (K, 3) at each frame time: the measured `w_meas` before the bounce `b`, after
    it the bounce model's spin out (also returned, (1, 3); None without a bounce) from the falling
    parabola's velocity at the contact."""
    spin = np.repeat(w_meas[None], len(times), axis=0)
    if b is None:
        return spin, None
    _, w_out = bounce(b.vel_in[None], w_meas[None], cfg)
    spin[times >= b.t] = w_out[0]
    return spin, w_out


def _hit_time(times: FloatArray, x: FloatArray, hit_plane_x_m: float) -> float:
    """When the fitted centres' x [m] (K,) first cross the hitting plane [s] (linear between frames);
    the last frame time where they never do."""
    cross = np.flatnonzero((x[:-1] > hit_plane_x_m) & (x[1:] <= hit_plane_x_m))
    if not cross.size:
        return float(times[-1])
    c = int(cross[0])
    return float(times[c] + (x[c] - hit_plane_x_m) / (x[c] - x[c + 1]) * (times[c + 1] - times[c]))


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
    return replace(track, pos=pos, spin=spin)


def thinned(flight: RealFlight, k: int) -> RealFlight:
    """The same flight seen by a slower rig: every `k`-th stamp and position as its observations, its
    truth (positions, effective states, bounce) still from every sample. The networks learn from the
    training flights at their own rate and at 1/k of it (`THINNED`: 75 and 50 Hz from the 150 Hz
    launcher tracks), so that another rig's rate is no new ground to them. Never for validation."""
    return replace(flight, obs_t=flight.obs_t[::k], obs_xyz=flight.obs_xyz[::k])


def validation_mask(tracks: Sequence[RecordedTrack]) -> NDArray[np.bool_]:
    """True for the validation tracks: the split `ttbot identify` makes of the same file (a fifth by
    hash of `line N`), so that validation tracks were seen neither by the identification nor here."""
    return identify.split([f"line {tr.source_line}" for tr in tracks])
