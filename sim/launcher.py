"""Ball launcher: named, seeded distributions of incoming balls.

Every ball leaves the opponent's side toward the robot (velocity x < 0) and is
aimed at a bounce point on the robot's half by shooting in the MuJoCo world
(bisection on the launch elevation, drag and Magnus included). A draw that
cannot land legally (heavy backspin at a speed that floats it long, say) is
drawn again, so every launched ball bounces first on the robot's half in the
arm-free world; balls from files carry no such promise. A serve (`serve`) is
aimed at a bounce on the server's own half instead, and kept only where it then
clears the net and bounces on the robot's half, as the rules require.

Spin types, for a ball with horizontal direction d: topspin w = s (z x d),
backspin w = -s (z x d), sidespin w = +-s z, none w = 0 (world frame, [rad/s]).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sim.ball import Ball
from sim.flight import fly
from sim.referee import EventKind
from ttbot.config import check
from ttbot.errors import ConfigError

FloatArray = NDArray[np.float64]
SPIN_TYPES = ("topspin", "backspin", "sidespin", "none")
ROBOT_BOUNCE_X_M = (-1.30, -0.15)  # where a launched ball may bounce on the robot's half [m]


@dataclass(frozen=True, kw_only=True)
class Distribution:
    """A family of incoming balls.

    Attributes:
        speed_mps: (min, max) launch speed [m/s].
        spin_radps: (min, max) spin magnitude [rad/s].
        spin_mix: probabilities of (topspin, backspin, sidespin, none).
        start_x_m, start_y_m, start_z_m: (min, max) release point [m] (z above the playing surface).
        bounce_x_m, bounce_y_m: (min, max) aimed bounce point on the robot's half [m]; for a serve,
            the aimed first bounce on the server's own half (x > 0).
        serve: the balls are serves: their first bounce is on the server's half, the next on the
            robot's.
    """

    speed_mps: tuple[float, float]
    spin_radps: tuple[float, float]
    spin_mix: tuple[float, float, float, float]
    start_x_m: tuple[float, float] = (1.40, 1.80)
    start_y_m: tuple[float, float] = (-0.50, 0.50)
    start_z_m: tuple[float, float] = (0.15, 0.40)
    bounce_x_m: tuple[float, float] = (-1.15, -0.35)
    bounce_y_m: tuple[float, float] = (-0.55, 0.55)
    serve: bool = False

    def __post_init__(self) -> None:
        for f in (
            "speed_mps",
            "spin_radps",
            "start_x_m",
            "start_y_m",
            "start_z_m",
            "bounce_x_m",
            "bounce_y_m",
        ):
            lo, hi = getattr(self, f)
            check(lo <= hi, self, f, "(min, max) with min <= max", (lo, hi))
        check(
            abs(sum(self.spin_mix) - 1.0) < 1e-9,
            self,
            "spin_mix",
            "probabilities summing to 1",
            self.spin_mix,
        )
        if self.serve:
            check(self.bounce_x_m[0] > 0, self, "bounce_x_m", "on the server's half (x > 0)", self.bounce_x_m)
        else:
            check(self.bounce_x_m[1] < 0, self, "bounce_x_m", "on the robot's half (x < 0)", self.bounce_x_m)
        check(self.speed_mps[0] > 0, self, "speed_mps", "positive speeds", self.speed_mps)


DISTRIBUTIONS: dict[str, Distribution] = {
    # recorded amateur rallies: moderate pace, modest spin of every kind
    "amateur": Distribution(speed_mps=(4.0, 8.0), spin_radps=(0.0, 100.0), spin_mix=(0.4, 0.3, 0.15, 0.15)),
    # serves from the server's racket behind the far end line, down onto its own half first: the
    # ranges of the 133 serves in Sony AI's elite match data (5-95 %: 4.2-9.5 m/s, 110-340 rad/s of
    # top-, back- and sidespin alike, released 0.17-0.35 m above the table 1.8-2.5 m from its centre,
    # first bounce 0.4-1.2 m from the net), both sides of the table
    "serve": Distribution(
        speed_mps=(4.5, 9.5),
        spin_radps=(100.0, 350.0),
        spin_mix=(0.3, 0.3, 0.3, 0.1),
        start_x_m=(1.75, 2.3),
        start_y_m=(-0.8, 0.8),
        start_z_m=(0.17, 0.35),
        bounce_x_m=(0.45, 1.2),
        serve=True,
    ),
    "topspin": Distribution(speed_mps=(5.0, 10.0), spin_radps=(50.0, 200.0), spin_mix=(1.0, 0.0, 0.0, 0.0)),
    "backspin": Distribution(speed_mps=(3.5, 7.0), spin_radps=(30.0, 150.0), spin_mix=(0.0, 1.0, 0.0, 0.0)),
    "flat": Distribution(speed_mps=(4.0, 8.0), spin_radps=(0.0, 0.0), spin_mix=(0.0, 0.0, 0.0, 1.0)),
    "elite": Distribution(
        speed_mps=(8.0, 15.0),
        spin_radps=(100.0, 500.0),
        spin_mix=(0.5, 0.25, 0.15, 0.10),
        start_z_m=(0.10, 0.35),
        bounce_x_m=(-1.25, -0.5),
    ),
}


def spin_vector(kind: str, rate_radps: float, vel: FloatArray, side_sign: float = 1.0) -> FloatArray:
    """The spin [rad/s] of type `kind` and magnitude `rate_radps` for a ball of velocity `vel` [m/s]."""
    d = np.array([vel[0], vel[1], 0.0]) / np.linalg.norm(vel[:2])
    axis = {
        "topspin": np.cross([0.0, 0.0, 1.0], d),
        "backspin": -np.cross([0.0, 0.0, 1.0], d),
        "sidespin": np.array([0.0, 0.0, side_sign]),
        "none": np.zeros(3),
    }[kind]
    return rate_radps * axis


def _velocity(speed: float, elevation: float, azimuth: float) -> FloatArray:
    return speed * np.array(
        [np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)]
    )


def _refine(
    start: FloatArray,
    bounce: FloatArray,
    speed: float,
    kind: str,
    rate: float,
    side: float,
    serve: bool = False,
) -> Ball | None:
    """Find the launch elevation and azimuth that land the ball on `bounce` (x, y) [m] in the MuJoCo world.

    Bisection on the elevation (a net or a short ball -> higher, a long one -> lower), then an azimuth
    correction for the sideways curve, repeated twice. None when the ball cannot bounce legally on the
    robot's half at this speed and spin (the launcher then draws another). A serve is aimed at its
    bounce on the server's half and kept only where its next bounce, with no net touched, is on the
    robot's half (`_legal_serve`).
    """
    aimed = EventKind.BOUNCE_OPPONENT if serve else EventKind.BOUNCE_ROBOT
    # what a miss of the aimed bounce says: a ball that first meets these was launched too low
    short = (EventKind.FLOOR,) if serve else (EventKind.NET, EventKind.BOUNCE_OPPONENT)

    def shoot(elev: float, azim: float) -> tuple[Ball, float, FloatArray | None]:
        vel = _velocity(speed, elev, azim)
        ball = Ball(pos=start, vel=vel, spin=spin_vector(kind, rate, vel, side), spin_type=kind)
        flight = fly(ball, duration_s=2.0, sample_dt_s=0.05, stop_at="first_bounce")
        first = flight.events[0].kind if flight.events else None
        if first == aimed:
            along = float(np.dot(flight.first_bounce_pos[:2] - start[:2], direction))
            return ball, along, flight.first_bounce_pos
        return ball, (-np.inf if first in short else np.inf), None

    target = float(np.linalg.norm(bounce - start[:2]))
    direction = (bounce - start[:2]) / target
    azim = float(np.arctan2(direction[1], direction[0]))
    best: tuple[Ball, FloatArray] | None = None
    for _ in range(2):
        lo, hi = np.radians(-15.0), np.radians(40.0)
        for _ in range(9):
            mid = 0.5 * (lo + hi)
            ball, along, landed = shoot(mid, azim)
            if landed is not None:
                best = (ball, landed)
            if along < target:
                lo = mid
            else:
                hi = mid
        if best is None:
            return None
        miss = best[1][:2] - bounce
        lateral = float(direction[0] * miss[1] - direction[1] * miss[0])  # 2D cross product
        azim -= lateral / target
    if serve:
        return best[0] if best is not None and _legal_serve(best[0]) else None
    if best is None or not ROBOT_BOUNCE_X_M[0] <= best[1][0] <= ROBOT_BOUNCE_X_M[1]:
        return None
    return best[0]


def _legal_serve(ball: Ball) -> bool:
    """Whether a serve, flown alone in the MuJoCo world, bounces on the server's half, then clears the
    net and bounces on the robot's half within `ROBOT_BOUNCE_X_M` (the robot's hitting room)."""
    flight = fly(ball, duration_s=2.0, sample_dt_s=0.05, stop_at="dead")
    kinds = [e.kind for e in flight.events]
    if kinds[:2] != [EventKind.BOUNCE_OPPONENT, EventKind.BOUNCE_ROBOT]:
        return False
    return ROBOT_BOUNCE_X_M[0] <= flight.events[1].pos[0] <= ROBOT_BOUNCE_X_M[1]


def launch(distribution: str, n: int, seed: int) -> list[Ball]:
    """`n` incoming balls of the named distribution; the same seed gives the same balls."""
    if distribution not in DISTRIBUTIONS:
        raise ConfigError(f"unknown ball distribution {distribution!r}; known: {sorted(DISTRIBUTIONS)}")
    if n < 0:
        raise ConfigError(f"number of balls must be >= 0, got {n}")
    dist = DISTRIBUTIONS[distribution]
    rng = np.random.default_rng(seed)
    balls: list[Ball] = []
    while len(balls) < n:
        start = np.array(
            [rng.uniform(*dist.start_x_m), rng.uniform(*dist.start_y_m), rng.uniform(*dist.start_z_m)]
        )
        bounce = np.array([rng.uniform(*dist.bounce_x_m), rng.uniform(*dist.bounce_y_m)])
        speed = rng.uniform(*dist.speed_mps)
        kind = SPIN_TYPES[int(rng.choice(4, p=dist.spin_mix))]
        rate = rng.uniform(*dist.spin_radps)
        side = float(rng.choice([-1.0, 1.0]))
        ball = _refine(start, bounce, speed, kind, rate, side, dist.serve)
        if ball is not None:
            balls.append(ball)
    return balls
