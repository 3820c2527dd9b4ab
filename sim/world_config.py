"""The parameters of the MuJoCo world (`WorldConfig`: timestep, the ball model it flies, how it bounces
the ball and the contact parameters fitted by `sim.contact_fit`) and per-trial ball variants
(`sample_ball`)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from prediction.coefficients import DEFAULT, PhysicsConfig
from ttbot.config import check, check_positive, check_range

RESTITUTION_SPEEDS_MPS = (1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0)
"""Normal impact speeds [m/s] over which a ball model's restitution is averaged for the contact."""


def mean_restitution(ball: PhysicsConfig) -> float:
    """The ball model's normal restitution [-] averaged over normal impacts of 1-4 m/s."""
    return float(
        np.mean(np.interp(RESTITUTION_SPEEDS_MPS, ball.restitution_speeds_mps, ball.restitution_values))
    )


@dataclass(frozen=True, kw_only=True)
class WorldConfig:
    """Physical parameters of the MuJoCo world (SI units).

    The table bounce is exact by default (`table_bounce` "model", see `sim.world`): on 40
    launcher balls each of the amateur, topspin and backspin distributions the velocity 4 ms after the
    first bounce differs from the ball model's (`prediction.physics.rollout` from the state 3 ms
    before it) by a median of 0.002 m/s (90th percentile 0.004), against 0.15-0.34 m/s (0.35-0.58)
    with MuJoCo's contact; the restitution is the model's (0.95 measured that way, model 0.95, against
    0.87-0.92 with the contact).

    The ball-table contact (the fallback, or every bounce with `table_bounce` "contact") was fitted by
    `sim.contact_fit` (python -m sim.contact_fit): over 136 impacts (normal speeds 1-4 m/s, the ball
    moving at 0-5 m/s along the table, the contact point slipping at 0.5-8 m/s forward, back and
    sideways: topspin kicks, backspin checks) MuJoCo's bounce differs from the model's
    (`prediction.physics.bounce`, the identified ball: restitution 0.958, slip gain 0.415, friction
    0.286, spin coupling 0.856) by a median (90th percentile) of 0.017 (0.14) in restitution, 0.047
    (0.15) m/s in the outgoing tangential velocity, 3.2 (11) rad/s in the outgoing spin and 0.08 (0.31)
    m/s in the outgoing velocity. A ball without slip comes back with restitution 0.964-0.97 (the
    model's 0.958: the damping is a compromise, because MuJoCo's soft elliptic cone lowers the
    restitution of sliding impacts, down to ~0.6 at 1 m/s with 8 m/s of slip, where a friction strong
    enough to reach the rolling limit raises the normal force early in the contact). MuJoCo's ball is
    rigid: its friction removes at most the rolling limit 0.4 of the slip (the model's slip gain 0.415)
    and couples spin to it as a rigid ball; the soft contact's smaller effective radius under
    penetration makes the spin after the bounce agree to a few percent nonetheless (a median of 3
    rad/s). impratio has no effect. Restitutions below 0.86 (`sample_ball` clips at 0.8) bounce at
    0.86-0.87: above ~80 1/s of damping MuJoCo's restitution stops falling at normal speeds over 3 m/s.

    Attributes:
        timestep_s: integration step [s].
        ball: the ball model the world flies (aerodynamics, spin decay, gravity, mass and inertia) and
            bounces (exactly, or through the contact: restitution through `ball_table_damping_map`,
            the Coulomb cap through `ball_table_friction_scale`).
        table_bounce: "model": `World.step` bounces the ball on the table by the ball model's
            `bounce_one`; "contact": MuJoCo's ball-table contact bounces it.
        table_bounce_min_speed_mps: slower falls onto the table [m/s] (a ball settling or rolling) are
            left to the contact.
        impratio: MuJoCo's frictional-to-normal impedance ratio of elliptic cones [-]. With solimp
            0.98-0.99 the friction rows' regularisation is already ~1 % of their inverse inertia, so
            the friction is set by its reference damping (`ball_table_friction_damping`) and the bounce
            hardly changes with impratio (10 or 100 move the match's medians by < 0.005); left at 1.
        ball_table_stiffness: ball-table contact stiffness [N/m per kg] (solref[0] = -stiffness).
        ball_table_damping_map: (restitution [-], contact damping [1/s]) pairs, increasing in
            restitution: the damping (-solref[1]) that best bounces a ball of that restitution (fitted
            by `sim.contact_fit` over its impacts; linearly interpolated, clamped at the ends).
        ball_table_friction_damping: reference damping of the contact's friction rows [1/s]
            (solreffriction = (0, -damping)): how fast friction removes the contact point's slip.
        ball_table_friction_scale: MuJoCo's sliding friction = this times the ball model's `friction`.
        ball_table_solimp: contact solimp [-].
        ball_net_solref: contact solref ball-net (time constant [s], damping ratio [-]); the net absorbs.
        ball_floor_solref: contact solref ball-floor (time constant [s], damping ratio [-]).
    """

    timestep_s: float = 0.001
    ball: PhysicsConfig = DEFAULT
    table_bounce: str = "model"
    table_bounce_min_speed_mps: float = 0.1
    impratio: float = 1.0
    ball_table_stiffness: float = 1_000_000.0
    ball_table_damping_map: tuple[tuple[float, float], ...] = (
        (0.86, 76.22), (0.88, 64.21), (0.90, 52.36), (0.93, 34.93), (0.96, 17.46), (0.99, 0.74),
    )  # fmt: skip
    ball_table_friction_damping: float = 620.5
    ball_table_friction_scale: float = 0.993
    ball_table_solimp: tuple[float, float, float] = (0.98, 0.99, 0.001)
    ball_net_solref: tuple[float, float] = (0.002, 1.0)
    ball_floor_solref: tuple[float, float] = (0.004, 0.3)

    def __post_init__(self) -> None:
        check_positive(self, "timestep_s", "impratio", "ball_table_stiffness")
        check_range(self, "timestep_s", 1e-5, 0.005)
        check_range(self, "table_bounce_min_speed_mps", 0.0, 5.0)
        check(
            self.table_bounce in ("model", "contact"),
            self,
            "table_bounce",
            "'model' or 'contact'",
            self.table_bounce,
        )
        check_range(self, "ball_table_friction_damping", 0.0, 1e4)
        check_range(self, "ball_table_friction_scale", 0.0, 5.0)
        check(isinstance(self.ball, PhysicsConfig), self, "ball", "a PhysicsConfig", self.ball)
        dm = self.ball_table_damping_map
        check(
            len(dm) >= 2
            and all(len(p) == 2 and 0 < p[0] <= 1 and p[1] >= 0 for p in dm)
            and all(b[0] > a[0] for a, b in zip(dm, dm[1:], strict=False)),
            self,
            "ball_table_damping_map",
            "(restitution in (0, 1], damping >= 0) pairs, >= 2, increasing in restitution",
            dm,
        )
        check(
            len(self.ball_table_solimp) == 3, self, "ball_table_solimp", "3 numbers", self.ball_table_solimp
        )
        values = [*self.ball_table_solimp, *self.ball_net_solref, *self.ball_floor_solref]
        check(bool(np.all(np.isfinite(values))), self, "contact parameters", "finite", values)

    def table_damping(self, ball: PhysicsConfig | None = None) -> float:
        """Ball-table contact damping [1/s] that bounces `ball` (default `self.ball`) with its restitution."""
        e = mean_restitution(ball or self.ball)
        es, bs = zip(*self.ball_table_damping_map, strict=True)
        return float(np.interp(e, es, bs))

    def table_solref(self, ball: PhysicsConfig | None = None) -> tuple[float, float]:
        """Ball-table solref (-stiffness [N/m per kg], -damping [1/s]) for `ball` (default `self.ball`)."""
        return (-self.ball_table_stiffness, -self.table_damping(ball))

    def table_friction(self, ball: PhysicsConfig | None = None) -> float:
        """MuJoCo's ball-table sliding friction [-] for `ball` (default `self.ball`)."""
        return self.ball_table_friction_scale * (ball or self.ball).friction


def sample_ball(
    cfg: PhysicsConfig, rng: np.random.Generator, lift_clip: tuple[float, float] = (0.5, 1.5)
) -> PhysicsConfig:
    """One real ball's variant of the model `cfg`, drawn from its spreads (a per-trial ball).

    The lift (slope and asymptote together) is scaled by a log-normal factor of mean 1 and relative
    standard deviation `cfg.lift_spread`, clipped to `lift_clip`; the restitution table is shifted by
    a normal of standard deviation `cfg.restitution_spread`, each value clipped to [0.8, 0.99]. The
    variant's own spreads are 0 (it is one ball).
    """
    sigma = math.sqrt(math.log1p(cfg.lift_spread**2))
    factor = float(np.clip(math.exp(rng.normal(-0.5 * sigma**2, sigma)) if sigma else 1.0, *lift_clip))
    shift = float(rng.normal(0.0, cfg.restitution_spread)) if cfg.restitution_spread else 0.0
    return dataclasses.replace(
        cfg,
        lift_slope=cfg.lift_slope * factor,
        lift_max=cfg.lift_max * factor,
        restitution_values=tuple(float(np.clip(e + shift, 0.8, 0.99)) for e in cfg.restitution_values),
        restitution_spread=0.0,
        lift_spread=0.0,
    )
