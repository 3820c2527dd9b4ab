"""A recorded track smoothed on its frame times, for `prediction.real_flights`.

- `usable_end`: how much of a track is one flight with at most one table bounce (it ends before the
  ball turns toward +x, `REVERSAL_M`; before a gap in the stamps longer than `MAX_GAP_S`; before the
  lowest sample of a second bounce);
- `recorded_bounce`: the first bounce, where the parabolas fitted to `BOUNCE_FIT` samples on each
  side of the lowest sample meet (else where the falling one reaches z = ball radius), with the
  velocities just before and after it;
- `local_fits`: each sample's local quadratic least-squares fit over `HALF_WINDOW` samples on each
  side, within its own side of the bounce, the rig's glitches (`OUTLIER_M` from the fit of their
  neighbours) left out.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from prediction import identify_data
from prediction.physics import DEFAULT

FloatArray = NDArray[np.float64]
HALF_WINDOW = 6  # samples each side of the local quadratic fits [-]
BOUNCE_FIT = 6  # samples each side of the lowest one for the bounce parabolas [-]
OUTLIER_M = 0.006  # a sample this far from its local fit is left out of the fits [m]
MAX_GAP_S = 0.05  # a longer gap between stamps ends the usable track [s]
REVERSAL_M = 0.003  # a step this far toward +x ends the usable track (the ball was hit) [m]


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
