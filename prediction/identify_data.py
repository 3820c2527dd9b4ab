"""The recorded data the ball model is identified from (`prediction.identify`).

Two kinds of flight:

- track segments (`Segment`, `track_segment`): the free flight of a sampled track before its first
  bounce, its jittered stamps replaced by the evenly spaced frame times they stand for
  (`regular_times`), with its measured spin;
- event flights (`EventFlights`): pairs of rally events, the state after one (a shot or a bounce)
  and where and when the ball next bounced.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from prediction.recorded import Event, first_bounce_bottom

FloatArray = NDArray[np.float64]


def regular_times(t: FloatArray) -> FloatArray:
    """Evenly spaced frame times [s] that jittered stamps `t` stand for (dropped frames kept as gaps).

    The frame period b is searched within +-10 % of the median gap between stamps: for each b the
    frames' phase is the circular mean of t / b mod 1, each stamp goes to its nearest frame, and the
    b of least squared residual wins; a least-squares line through (frame, stamp) gives the times.
    Right while the jitter stays below half a frame.
    """
    t = np.asarray(t, dtype=np.float64)
    if t.size < 3:
        return t.copy()
    step = float(np.median(np.diff(t)))
    if not step > 0:
        return t.copy()
    rel = t - t[0]
    best, best_k = math.inf, np.arange(t.size, dtype=np.float64)
    for b in step * np.linspace(0.9, 1.1, 201):
        u = rel / b
        phase = math.atan2(np.sin(2 * np.pi * u).mean(), np.cos(2 * np.pi * u).mean()) / (2 * np.pi)
        k = np.round(u - phase)
        if np.any(np.diff(k) < 1):  # two stamps on one frame
            continue
        cost = float(np.sum((u - phase - k) ** 2))
        if cost < best:
            best, best_k = cost, k
    slope, icept = np.polyfit(best_k, t, 1)
    return icept + slope * best_k


def first_bounce_index(pos: FloatArray) -> int | None:
    """Index of the lowest sample at a track's first bounce (z < 0.06 m, falling then rising; the last of
    a run of equal lowest heights), or None (`recorded.first_bounce_bottom`)."""
    bottom = first_bounce_bottom(pos[:, 2])
    return None if bottom is None else bottom[1]


@dataclass(frozen=True)
class Segment:
    """A recorded free flight: times from its first sample [s] (K,), centres [m] (K, 3), spin [rad/s]."""

    t: FloatArray
    pos: FloatArray
    spin: FloatArray
    name: str = ""


def track_segment(t: FloatArray, pos: FloatArray, spin: FloatArray, name: str = "", min_points: int = 10) -> (
    Segment | None
):  # fmt: skip
    """A track's free flight before its first bounce (the two samples nearest the bounce dropped), or None
    when it has fewer than `min_points` samples."""
    ts = regular_times(t)
    j = first_bounce_index(pos)
    end = len(ts) if j is None else max(j - 1, 0)
    if end < min_points:
        return None
    return Segment(ts[:end] - ts[0], np.asarray(pos[:end], dtype=np.float64), np.asarray(spin, float), name)


@dataclass(frozen=True)
class EventFlights:
    """Flights from rally events: the state after event a (pos [m], vel [m/s], spin [rad/s], (N, 3)),
    the next bounce's centre [m] (N, 3) and time after a [s] (N,), and each flight's kind ('a>b')."""

    pos: FloatArray
    vel: FloatArray
    spin: FloatArray
    bounce_pos: FloatArray
    dt: FloatArray
    kinds: tuple[str, ...]
    after: tuple[Event, ...] = field(default=())

    @staticmethod
    def of(pairs: Sequence[tuple[Event, Event]]) -> EventFlights:
        """The flights of (event, next bounce) pairs."""
        if not pairs:
            z = np.zeros((0, 3))
            return EventFlights(z, z, z, z, np.zeros(0), ())
        a, b = zip(*pairs, strict=True)
        return EventFlights(
            np.array([e.pos for e in a]),
            np.array([e.vel for e in a]),
            np.array([e.spin for e in a]),
            np.array([e.pos for e in b]),
            np.array([y.t - x.t for x, y in pairs]),
            tuple(f"{x.kind}>{y.kind}" for x, y in pairs),
            tuple(b),
        )

    def __len__(self) -> int:
        return len(self.dt)

    def subset(self, mask: NDArray[np.bool_]) -> EventFlights:
        """The flights where `mask` holds."""
        idx = np.flatnonzero(mask)
        return EventFlights(
            self.pos[idx],
            self.vel[idx],
            self.spin[idx],
            self.bounce_pos[idx],
            self.dt[idx],
            tuple(self.kinds[i] for i in idx),
            tuple(self.after[i] for i in idx) if self.after else (),
        )
