"""Coefficients of the ball flight and bounce model, with their sources (equations in `prediction.physics`).

`DEFAULT`, what the predictor, the planner and the MuJoCo world fly by default, is the ball identified
from real recorded flights by `ttbot identify` (`prediction.identify`): prediction/models/ball.toml,
with its card ball.card.json (the data, the command, the residuals on the training and validation
splits). To fly a ball identified on your own table, give its file to any command
(`--ball-model FILE`), set $TTBOT_BALL_MODEL, or load it with `ttbot.config.load(PhysicsConfig, path)`.
`PhysicsConfig()`'s field defaults are the model this project started from (MuJoCo's fluid ball
with Google DeepMind's coefficients, C_D 0.47 and a linear Magnus term C_M 0.5, which curves
spinning balls several times too much); tests use them as a fixed, data-independent ball.
Published ranges as a sanity check: C_D 0.40-0.55, table restitution 0.88-0.95, friction 0.1-0.25.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

from prediction.table import BALL_MASS_KG, BALL_RADIUS_M, GRAVITY_MPS2
from ttbot.config import check, check_positive, check_range, load


@dataclass(frozen=True, kw_only=True)
class PhysicsConfig:
    """Coefficients of the flight and bounce model (defaults: the MuJoCo world of `sim.world`).

    Attributes:
        gravity_mps2: gravitational acceleration [m/s^2].
        ball_radius_m: [m]. ball_mass_kg: [kg]. ball_inertia_kgm2: moment of inertia [kg m^2].
        air_density_kgpm3: [kg/m^3]. air_viscosity_pas: [Pa s].
        drag_coefficient: C_D [-] (published 0.40-0.55).
        lift_slope: dC_L/dS [-], the lift coefficient's slope against the spin ratio S = r |w| / |v| at
            low spin (a linear Magnus force k_m (w x v) has k_m = rho pi r^3 lift_slope / (2 m)).
        lift_max: C_L's asymptote at high spin ratio [-]; `inf` keeps the lift linear in the spin.
        spin_decay_per_s: spin decay rate k_w, dw/dt = -k_w w [1/s].
        restitution_speeds_mps: normal impact speeds [m/s] of the restitution table (increasing).
        restitution_values: normal restitution e [-] at those speeds, linearly interpolated (published
            0.88-0.95).
        slip_gain: fraction of the contact-point slip velocity the table's friction removes from the
            ball centre's tangential velocity in one bounce when the ball grips [-] (0.4: a rigid
            hollow ball that ends the bounce rolling).
        friction: Coulomb friction coefficient that caps the tangential impulse [-] (published 0.1-0.25).
        bounce_spin_coupling: the spin's change at a bounce relative to a rigid ball's, whose friction
            impulse J changes the spin by r (e_z x J) / I [-] (1: rigid).
        restitution_spread: standard deviation of real balls' restitution around `restitution_values`
            [-] (the fit's residual spread; the world may draw it per ball, the predictor ignores it).
        lift_spread: relative standard deviation of real balls' lift around the model [-] (as above).
        dt_s: RK4 step [s].
    """

    gravity_mps2: float = GRAVITY_MPS2
    ball_radius_m: float = BALL_RADIUS_M
    ball_mass_kg: float = BALL_MASS_KG
    ball_inertia_kgm2: float = 2.0 / 3.0 * BALL_MASS_KG * BALL_RADIUS_M**2
    air_density_kgpm3: float = 1.225
    air_viscosity_pas: float = 1.8e-5
    drag_coefficient: float = 0.47
    lift_slope: float = 1.333
    lift_max: float = math.inf
    spin_decay_per_s: float = 0.005
    restitution_speeds_mps: tuple[float, ...] = (0.5, 1.0, 2.0, 3.0, 4.0, 6.0, 8.0)
    restitution_values: tuple[float, ...] = (0.997, 0.911, 0.897, 0.892, 0.890, 0.918, 0.938)
    slip_gain: float = 0.055
    friction: float = 0.1
    bounce_spin_coupling: float = 1.0
    restitution_spread: float = 0.0
    lift_spread: float = 0.0
    dt_s: float = 0.01

    def __post_init__(self) -> None:
        check_positive(self, "gravity_mps2", "ball_radius_m", "ball_mass_kg", "ball_inertia_kgm2", "dt_s")
        check_range(self, "air_density_kgpm3", 0.0, 2.0)
        check_range(self, "air_viscosity_pas", 0.0, 1e-3)
        check_range(self, "drag_coefficient", 0.0, 2.0)
        check_range(self, "lift_slope", 0.0, 5.0)
        check(self.lift_max > 0, self, "lift_max", "> 0 (inf: linear lift)", self.lift_max)
        check_range(self, "spin_decay_per_s", 0.0, 10.0)
        check_range(self, "slip_gain", 0.0, 1.0)
        check_range(self, "friction", 0.0, 2.0)
        check_range(self, "bounce_spin_coupling", 0.0, 3.0)
        check_range(self, "restitution_spread", 0.0, 0.5)
        check_range(self, "lift_spread", 0.0, 2.0)
        check_range(self, "dt_s", 1e-4, 0.05)
        s, e = self.restitution_speeds_mps, self.restitution_values
        check(len(s) == len(e) and len(s) >= 1, self, "restitution_values", "one per speed", e)
        check(
            all(b > a for a, b in zip(s, s[1:], strict=False)),
            self,
            "restitution_speeds_mps",
            "increasing",
            s,
        )
        check(all(0.0 <= v <= 1.0 for v in e), self, "restitution_values", "in [0, 1]", e)

    @cached_property
    def k_drag(self) -> float:
        """Quadratic drag k_d = C_D rho pi r^2 / (2 m) [1/m]."""
        r = self.ball_radius_m
        return self.drag_coefficient * self.air_density_kgpm3 * math.pi * r * r / (2 * self.ball_mass_kg)

    @cached_property
    def k_viscous(self) -> float:
        """Stokes drag k_v = 6 pi mu r / m [1/s]."""
        return 6 * math.pi * self.air_viscosity_pas * self.ball_radius_m / self.ball_mass_kg

    @cached_property
    def k_magnus(self) -> float:
        """Low-spin Magnus gain k_m = rho pi r^3 lift_slope / (2 m) [-]: lift k_m (w x v) as S -> 0."""
        r = self.ball_radius_m
        return self.lift_slope * self.air_density_kgpm3 * math.pi * r**3 / (2 * self.ball_mass_kg)

    @cached_property
    def lift_saturation(self) -> float:
        """1 / S_sat = lift_slope / lift_max [-] (0 for a linear lift); see `magnus_gain`."""
        return self.lift_slope / self.lift_max if self.lift_slope > 0 else 0.0

    @cached_property
    def k_spin_decay(self) -> float:
        """Spin decay rate k_w [1/s] (alias of `spin_decay_per_s`)."""
        return self.spin_decay_per_s

    def magnus_gain(self, speed_mps: float, spin_radps: float) -> float:
        """Magnus gain k [-] at this speed [m/s] and spin magnitude [rad/s]: the lift is k (w x v).

        C_L(S) = c S / (1 + c S / C_max) with S = r |w| / |v| gives k = k_m / (1 + S c / C_max).
        """
        if self.lift_saturation == 0.0 or speed_mps <= 1e-9:
            return self.k_magnus
        return self.k_magnus / (1.0 + self.lift_saturation * self.ball_radius_m * spin_radps / speed_mps)


MODELS_DIR = Path(__file__).parent / "models"
SHIPPED_BALL = MODELS_DIR / "ball.toml"
BALL_MODEL_ENV = "TTBOT_BALL_MODEL"
"""Environment variable naming another ball model file (TOML/YAML of `PhysicsConfig` fields) to fly by
default instead of the shipped one; read once, at import (`ttbot --ball-model FILE` sets it)."""


def ball_model_path() -> Path:
    """The ball model file `DEFAULT` is loaded from: $TTBOT_BALL_MODEL if set, else the shipped ball."""
    return Path(os.environ.get(BALL_MODEL_ENV) or SHIPPED_BALL)


DEFAULT = load(PhysicsConfig, ball_model_path())
"""The ball the world and the predictor fly by default: the identified one (prediction/models/ball.toml,
its card ball.card.json), or the file $TTBOT_BALL_MODEL names."""
