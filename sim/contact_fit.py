"""Tune the MuJoCo ball-table contact to the ball model's table bounce (`prediction.physics.bounce`).

The world bounces the ball on the table by the model itself by default (`sim.world_config.WorldConfig`
table_bounce "model"); this contact is its fallback (edge hits, a ball settling on the table) and
the whole bounce with table_bounce "contact". The fit below drives MuJoCo's contact alone.

Balls are bounced in a gravity-free, air-free copy of the world (so that the velocity just before
and just after contact are the impact's own) over a grid of impacts: normal speeds 1-4 m/s, the
ball moving along the table at 0-5 m/s, the contact point slipping at 0.5-8 m/s forward and back
(topspin and backspin), and some slipping sideways. MuJoCo's outgoing velocity and spin are
compared with the model's; `fit` adjusts the contact's stiffness, damping, friction damping
(solreffriction) and friction with scipy's Nelder-Mead, and `fit_damping_map` the damping that
gives each restitution (for balls of other restitution, e.g. `sim.world_config.sample_ball`).

    python -m sim.contact_fit            # fit, print the WorldConfig numbers and the match

MuJoCo's contact is a rigid ball: its friction impulse changes the spin by the rigid ratio (the
model's `bounce_spin_coupling` 1) and it can remove at most the rolling limit 0.4 of the slip from
the centre's velocity (1 / (1 + m r^2 / I)). Its soft elliptic cone also couples the two: while
the ball slides, the friction rows' demand raises the normal force in the compression phase, which
lowers the restitution; so a friction strong enough to reach the rolling limit costs restitution
on sliding impacts, and the fit is a compromise (see `WorldConfig`'s docstring for the match).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

from prediction.coefficients import DEFAULT, PhysicsConfig
from prediction.physics import bounce
from prediction.table import BALL_RADIUS_M
from sim.world import World, build_world
from sim.world_config import WorldConfig, mean_restitution

FloatArray = NDArray[np.float64]
SPIN_WEIGHT = 0.5
"""Weight of the contact-point spin error r |dw| against the velocity error in the fit [-]."""


@dataclass(frozen=True, kw_only=True)
class ContactParams:
    """The ball-table contact's tunable parameters (MuJoCo units).

    Attributes:
        stiffness: solref[0] = -stiffness [N/m per kg].
        damping: solref[1] = -damping [1/s].
        friction_damping: solreffriction = (0, -friction_damping) [1/s].
        friction: sliding friction [-].
        impratio: MuJoCo option impratio [-].
    """

    stiffness: float
    damping: float
    friction_damping: float
    friction: float
    impratio: float = 1.0

    @classmethod
    def of(cls, config: WorldConfig, ball: PhysicsConfig | None = None) -> ContactParams:
        """The parameters `config` gives the contact for `ball` (default `config.ball`)."""
        return cls(
            stiffness=config.ball_table_stiffness,
            damping=config.table_damping(ball),
            friction_damping=config.ball_table_friction_damping,
            friction=config.table_friction(ball),
            impratio=config.impratio,
        )


def impact_grid() -> tuple[FloatArray, FloatArray]:
    """Velocities [m/s] and spins [rad/s] just before the impacts, (N, 3) each.

    Normal speeds 1, 2, 3, 4 m/s; the ball moving toward -x at 0, 2 or 5 m/s with backspin or
    topspin such that the contact point slips along x at +-0.5, 1, 2, 4, 8 m/s; and, at 3 m/s along
    -x, sidespin about x such that the contact point also slips along y at +-2 and +-6 m/s.
    """
    r = BALL_RADIUS_M
    vel, spin = [], []
    for vz in (1.0, 2.0, 3.0, 4.0):
        for vx in (0.0, -2.0, -5.0):
            for u in (-8.0, -4.0, -2.0, -1.0, -0.5, 0.5, 1.0, 2.0, 4.0, 8.0):
                vel.append((vx, 0.0, -vz))
                spin.append((0.0, (vx - u) / r, 0.0))  # slip u_x = v_x - r w_y
        for uy in (-6.0, -2.0, 2.0, 6.0):
            vel.append((-3.0, 0.0, -vz))
            spin.append((uy / r, 0.0, 0.0))  # slip u_y = v_y + r w_x
    return np.array(vel), np.array(spin)


def bounce_world(config: WorldConfig | None = None) -> World:
    """A copy of the world without gravity or air (the ball model's aerodynamics off)."""
    world = build_world(config or WorldConfig())
    world.aero = False
    world.model.opt.gravity[:] = 0.0
    return world


def set_contact(world: World, params: ContactParams) -> None:
    """Write `params` into the compiled world's ball-table pair (and impratio) at run time."""
    m, p = world.model, world.table_pair
    m.pair_solref[p] = (-params.stiffness, -params.damping)
    m.pair_solreffriction[p] = (0.0, -params.friction_damping)
    m.pair_friction[p][:2] = params.friction
    m.opt.impratio = params.impratio


def mujoco_bounce(world: World, vel: FloatArray, spin: FloatArray) -> tuple[FloatArray, FloatArray]:
    """MuJoCo's velocity [m/s] and world-frame spin [rad/s] after each impact of `vel`, `spin` (N, 3).

    The ball starts 0.5 mm above the table (no gravity: it flies in at `vel`) and is followed until
    the contact has ended.
    """
    m, d, r = world.model, world.data, BALL_RADIUS_M
    qp, qv = world.ball_qpos_adr, world.ball_qvel_adr
    out_v, out_w = np.empty_like(vel), np.empty_like(spin)
    rot = np.empty(9)
    for i, (v, w) in enumerate(zip(vel, spin, strict=True)):
        mujoco.mj_resetData(m, d)
        d.qpos[qp : qp + 7] = (0.7, 0.3, r + 0.0005, 1.0, 0.0, 0.0, 0.0)
        d.qvel[qv : qv + 3] = v
        d.qvel[qv + 3 : qv + 6] = w
        touched = False
        for _ in range(100):
            mujoco.mj_step(m, d)
            if d.ncon:
                touched = True
            elif touched:
                break
        mujoco.mju_quat2Mat(rot, d.qpos[qp + 3 : qp + 7])
        out_v[i] = d.qvel[qv : qv + 3]
        out_w[i] = rot.reshape(3, 3) @ d.qvel[qv + 3 : qv + 6]
    return out_v, out_w


@dataclass(frozen=True)
class Match:
    """How MuJoCo's bounce compares with the model's over an impact grid (medians and 90th percentiles).

    Attributes:
        restitution: |e_mujoco - e_model| [-].
        tangential: |v_t,mujoco - v_t,model| after the bounce [m/s].
        spin: |w_mujoco - w_model| after the bounce [rad/s].
        velocity: |v_mujoco - v_model| after the bounce (3D) [m/s].
        mean_restitution: MuJoCo's mean restitution [-] over the impacts (the model's: `model_restitution`).
        model_restitution: the model's mean restitution [-].
    """

    restitution_median: float
    restitution_p90: float
    tangential_median: float
    tangential_p90: float
    spin_median: float
    spin_p90: float
    velocity_median: float
    velocity_p90: float
    mean_restitution: float
    model_restitution: float

    def line(self) -> str:
        """One line: the medians (90th percentiles)."""
        return (
            f"restitution error {self.restitution_median:.3f} ({self.restitution_p90:.3f}), "
            f"tangential velocity error {self.tangential_median:.3f} ({self.tangential_p90:.3f}) m/s, "
            f"spin error {self.spin_median:.1f} ({self.spin_p90:.1f}) rad/s, "
            f"velocity error {self.velocity_median:.3f} ({self.velocity_p90:.3f}) m/s; "
            f"mean restitution {self.mean_restitution:.3f} (model {self.model_restitution:.3f})"
        )


def compare(
    world: World, params: ContactParams, ball: PhysicsConfig = DEFAULT, grid: tuple | None = None
) -> tuple[Match, FloatArray]:
    """Bounce the grid in `world` with `params` and compare with `bounce(.., ball)`; (match, residuals).

    The residuals (N, 5) are the outgoing velocity's error [m/s] and the contact-point spin error
    r (w_x, w_y) [m/s] weighted by `SPIN_WEIGHT`.
    """
    vel, spin = grid if grid is not None else impact_grid()
    set_contact(world, params)
    vo, wo = mujoco_bounce(world, vel, spin)
    vm, wm = bounce(vel, spin, ball)
    vz = -vel[:, 2]
    de = np.abs(vo[:, 2] - vm[:, 2]) / vz
    dt = np.linalg.norm((vo - vm)[:, :2], axis=1)
    dw = np.linalg.norm(wo - wm, axis=1)
    dv = np.linalg.norm(vo - vm, axis=1)
    med, p90 = (lambda a: float(np.median(a))), (lambda a: float(np.percentile(a, 90)))
    match = Match(
        restitution_median=med(de), restitution_p90=p90(de), tangential_median=med(dt),
        tangential_p90=p90(dt), spin_median=med(dw), spin_p90=p90(dw), velocity_median=med(dv),
        velocity_p90=p90(dv), mean_restitution=float(np.mean(vo[:, 2] / vz)),
        model_restitution=float(np.mean(vm[:, 2] / vz)),
    )  # fmt: skip
    res = np.concatenate([vo - vm, SPIN_WEIGHT * BALL_RADIUS_M * (wo - wm)[:, :2]], axis=1)
    return match, res


def _cost(res: FloatArray) -> float:
    return float(np.mean(np.sum(res**2, axis=1)))


def fit(
    ball: PhysicsConfig = DEFAULT, start: ContactParams | None = None, max_evals: int = 400
) -> tuple[ContactParams, Match]:
    """Fit stiffness, damping, friction damping and friction to `bounce(.., ball)` over `impact_grid`.

    Nelder-Mead on the mean squared outgoing-velocity error plus the weighted spin error; the
    stiffness is kept in [1e6, 2e6] N/m per kg (softer lets a 25 m/s ball sink through the table's
    3 cm, stiffer is unstable at 1 ms steps), the friction damping below 1000 1/s (stable at 1 ms).
    """
    from scipy.optimize import minimize

    config = WorldConfig(ball=ball)
    world = bounce_world(config)
    grid = impact_grid()
    s = start or ContactParams.of(config)

    def unpack(x: FloatArray) -> ContactParams:
        return ContactParams(
            stiffness=float(np.clip(math.exp(x[0]), 1e6, 2e6)),
            damping=float(np.clip(x[1], 0.0, 200.0)),
            friction_damping=float(np.clip(x[2], 0.0, 1000.0)),
            friction=float(np.clip(x[3], 0.01, 2.0)),
            impratio=s.impratio,
        )

    def cost(x: FloatArray) -> float:
        return _cost(compare(world, unpack(x), ball, grid)[1])

    x0 = np.array([math.log(s.stiffness), s.damping, s.friction_damping, s.friction])
    simplex = np.array(
        [x0, x0 + [0.3, 0, 0, 0], x0 + [0, 8, 0, 0], x0 + [0, 0, 150, 0], x0 + [0, 0, 0, 0.05]]
    )
    bounds = [(math.log(1e6), math.log(2e6)), (0.0, 200.0), (0.0, 1000.0), (0.01, 2.0)]
    result = minimize(
        cost, x0, method="Nelder-Mead", bounds=bounds,
        options={"maxfev": max_evals, "initial_simplex": simplex, "xatol": 1e-3, "fatol": 1e-6},
    )  # fmt: skip
    best = unpack(result.x)
    return best, compare(world, best, ball, grid)[0]


def fit_damping_map(
    params: ContactParams,
    ball: PhysicsConfig = DEFAULT,
    restitutions: tuple[float, ...] = (0.86, 0.88, 0.90, 0.93, 0.96, 0.99),
) -> tuple[tuple[float, float], ...]:
    """For each restitution, the damping [1/s] (others as `params`) that best bounces a ball of that
    (flat) restitution (the cost of `fit`): the (restitution, damping) pairs of
    `WorldConfig.ball_table_damping_map`.

    Dampings are searched in [0, 100] 1/s: above ~80 1/s MuJoCo's restitution stops falling at
    normal speeds over 3 m/s (the 1 ms steps resolve the ~3 ms contact in three), so restitutions
    below ~0.86 are not reached evenly over 1-4 m/s and the map starts at 0.86.
    """
    from scipy.optimize import minimize_scalar

    world = bounce_world(WorldConfig(ball=ball))
    grid = impact_grid()
    out = []
    for e in restitutions:
        b = dataclasses.replace(ball, restitution_speeds_mps=(1.0,), restitution_values=(e,))

        def cost(damping: float, b: PhysicsConfig = b) -> float:
            p = dataclasses.replace(params, damping=damping)
            return _cost(compare(world, p, b, grid)[1])

        r = minimize_scalar(cost, bounds=(0.0, 100.0), method="bounded", options={"xatol": 0.05})
        out.append((e, round(float(r.x), 2)))
    return tuple(out)


def main(argv: list[str] | None = None) -> int:
    """Fit the contact to the shipped ball model and print the WorldConfig numbers and the match."""
    ap = argparse.ArgumentParser(prog="python -m sim.contact_fit", description=__doc__.split("\n")[0])
    ap.add_argument("--max-evals", type=int, default=400, help="Nelder-Mead function evaluations")
    args = ap.parse_args(argv)
    config = WorldConfig()
    world = bounce_world(config)
    now = ContactParams.of(config)
    print(f"ball model: restitution {mean_restitution(DEFAULT):.4f}, slip gain {DEFAULT.slip_gain:.3f}, "
          f"friction {DEFAULT.friction:.3f}, spin coupling {DEFAULT.bounce_spin_coupling:.3f}")  # fmt: skip
    print(f"current defaults {now}:\n  {compare(world, now)[0].line()}")
    best, match = fit(DEFAULT, now, args.max_evals)
    print(f"fitted {best}:\n  {match.line()}")
    for ir in (10.0, 100.0):
        m = compare(world, dataclasses.replace(best, impratio=ir))[0]
        print(f"  with impratio {ir:g}: {m.line()}")
    dmap = fit_damping_map(best)
    print(f"damping map (restitution, damping [1/s]): {dmap}")
    tuned = WorldConfig(
        ball_table_stiffness=round(best.stiffness, -3),
        ball_table_damping_map=dmap,
        ball_table_friction_damping=round(best.friction_damping, 1),
        ball_table_friction_scale=round(best.friction / DEFAULT.friction, 3),
    )
    final = ContactParams.of(tuned)
    print(f"with the map's damping {final}:\n  {compare(world, final)[0].line()}")
    print(
        "WorldConfig: "
        f"ball_table_stiffness={tuned.ball_table_stiffness:.6g}, ball_table_damping_map={dmap}, "
        f"ball_table_friction_damping={tuned.ball_table_friction_damping:g}, "
        f"ball_table_friction_scale={tuned.ball_table_friction_scale:g}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
