"""Simulated ball trajectories for training and evaluating the predictor.

Each trajectory is one launcher ball flown alone in a MuJoCo world whose ball (drag, lift,
restitution, table friction) is drawn at random around the identified model the world flies by
default (`sim.world_config.WorldConfig().ball`, so that the predictor's nominal model is never exactly
right), then observed through a perception noise model:
Gaussian 3D noise per axis at the camera rate, drop-outs, gross outliers and the odd swapped
(out-of-order) pair of observations.

Ground truth is the MuJoCo state at every camera instant; the hitting-plane crossing is
interpolated from it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from sim.flight import fly
from sim.launcher import launch
from sim.world import build_world
from sim.world_config import WorldConfig, mean_restitution, sample_ball
from ttbot.config import check, check_positive, check_range

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, kw_only=True)
class NoiseConfig:
    """The perception noise model applied to true ball centres.

    Attributes:
        rate_hz: observation rate [Hz].
        std_m: Gaussian noise per axis [m].
        dropout: probability an observation is missing [-].
        outlier_rate: probability an observation is an outlier [-].
        outlier_std_m: outlier displacement per axis (Gaussian) [m].
        swap_rate: probability an observation arrives after the next one [-].
    """

    rate_hz: float = 200.0
    std_m: float = 0.002
    dropout: float = 0.02
    outlier_rate: float = 0.005
    outlier_std_m: float = 0.1
    swap_rate: float = 0.01

    def __post_init__(self) -> None:
        check_positive(self, "rate_hz", "outlier_std_m")
        check_range(self, "std_m", 0.0, 0.1)
        for f in ("dropout", "outlier_rate", "swap_rate"):
            check_range(self, f, 0.0, 0.5)


@dataclass(frozen=True, kw_only=True)
class RandomisationConfig:
    """How the ball model the world flies is drawn per group of flights (around `WorldConfig().ball`).

    Lift and restitution are drawn from the model's own spreads (`sim.world_config.sample_ball`: a
    log-normal lift factor of relative std `lift_spread`, a normal restitution shift of std
    `restitution_spread`); drag and friction uniformly in the ranges below.

    Attributes:
        drag_scale: (min, max) factor on the drag coefficient [-].
        friction_scale: (min, max) factor on the table friction (the bounce's Coulomb cap) [-].
        spread: draw lift and restitution from the model's spreads (False: keep the model's).
        group: flights that share one drawn ball [-] (each world is compiled once).
    """

    drag_scale: tuple[float, float] = (0.9, 1.1)
    friction_scale: tuple[float, float] = (0.8, 1.2)
    spread: bool = True
    group: int = 10

    def __post_init__(self) -> None:
        for f in ("drag_scale", "friction_scale"):
            lo, hi = getattr(self, f)
            check(0 <= lo <= hi, self, f, "(min, max) with 0 <= min <= max", (lo, hi))
        check_range(self, "group", 1, 100_000)

    def draw(self, rng: np.random.Generator) -> WorldConfig:
        """One world configuration (the default world flying a drawn ball)."""
        base = WorldConfig().ball
        ball = sample_ball(base, rng) if self.spread else base
        ball = dataclasses.replace(
            ball,
            drag_coefficient=base.drag_coefficient * float(rng.uniform(*self.drag_scale)),
            friction=min(2.0, base.friction * float(rng.uniform(*self.friction_scale))),
        )
        return WorldConfig(ball=ball)


@dataclass(frozen=True, kw_only=True)
class DatasetConfig:
    """What to generate.

    Attributes:
        distribution: launcher distribution name.
        n: number of flights [-].
        seed: random seed (balls, worlds, noise).
        duration_s: longest flight [s].
        hit_plane_x_m: x of the robot's hitting plane [m].
        noise: perception noise model.
        randomise: how the ball is drawn (None: the default world's ball for every flight).
    """

    distribution: str = "amateur"
    n: int = 200
    seed: int = 0
    duration_s: float = 1.5
    hit_plane_x_m: float = -1.6
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    randomise: RandomisationConfig | None = field(default_factory=RandomisationConfig)

    def __post_init__(self) -> None:
        check_range(self, "n", 0, 1_000_000)
        check_positive(self, "duration_s")


@dataclass(frozen=True)
class Trajectory:
    """One flight, true and observed (times since release [s]).

    Attributes:
        times: true-state times [s] (K,) (the camera instants). pos, vel, spin: (K, 3) true states.
        bounce_t: first table bounce [s] (NaN if none). bounce_pos: centre there [m] (3,).
        hit_t: first crossing of the hitting plane [s] (NaN if none). hit_pos: centre there [m] (3,).
        obs_t: observation times in arrival order [s] (M,). obs_xyz: observed centres [m] (M, 3).
        outlier: whether each observation is an outlier (M,).
        world: the world parameters it flew in (for the record).
    """

    times: FloatArray
    pos: FloatArray
    vel: FloatArray
    spin: FloatArray
    bounce_t: float
    bounce_pos: FloatArray
    hit_t: float
    hit_pos: FloatArray
    obs_t: FloatArray
    obs_xyz: FloatArray
    outlier: NDArray[np.bool_]
    world: dict

    def true_pos(self, t: float) -> FloatArray:
        """True centre at time `t` [s], linearly interpolated [m]."""
        return np.array([np.interp(t, self.times, self.pos[:, k]) for k in range(3)])


def observe(
    times: FloatArray, pos: FloatArray, noise: NoiseConfig, rng: np.random.Generator
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """Apply the noise model to true centres `pos` (K, 3) at `times` (K,): (obs_t, obs_xyz, outlier)."""
    k = len(times)
    keep = rng.random(k) >= noise.dropout
    xyz = pos + rng.normal(0.0, noise.std_m, size=(k, 3))
    out = rng.random(k) < noise.outlier_rate
    xyz[out] += rng.normal(0.0, noise.outlier_std_m, size=(int(out.sum()), 3))
    order = np.flatnonzero(keep)
    order = order.copy()
    for i in range(len(order) - 1):
        if rng.random() < noise.swap_rate:
            order[i], order[i + 1] = order[i + 1], order[i]
    return times[order].copy(), xyz[order], out[order]


def _crossing(times: FloatArray, pos: FloatArray, x_plane: float) -> tuple[float, FloatArray]:
    below = np.flatnonzero((pos[:-1, 0] > x_plane) & (pos[1:, 0] <= x_plane))
    if below.size == 0:
        return float("nan"), np.full(3, np.nan)
    j = int(below[0])
    u = (pos[j, 0] - x_plane) / (pos[j, 0] - pos[j + 1, 0])
    return float(times[j] + u * (times[j + 1] - times[j])), pos[j] + u * (pos[j + 1] - pos[j])


def generate(config: DatasetConfig) -> list[Trajectory]:
    """Fly and observe `config.n` balls (deterministic in `config.seed`)."""
    rng = np.random.default_rng([config.seed, 7])
    balls = launch(config.distribution, config.n, config.seed)
    dt = 1.0 / config.noise.rate_hz
    out: list[Trajectory] = []
    world = None
    for i, ball in enumerate(balls):
        if config.randomise is not None and i % config.randomise.group == 0:
            world = build_world(config.randomise.draw(rng))
        elif world is None:
            world = build_world()
        f = fly(ball, world=world, duration_s=config.duration_s, sample_dt_s=dt, stop_at="dead")
        hit_t, hit_pos = _crossing(f.times, f.pos, config.hit_plane_x_m)
        obs_t, obs_xyz, outlier = observe(f.times, f.pos, config.noise, rng)
        wc, b = world.config, world.config.ball
        params = {
            "drag_coefficient": b.drag_coefficient,
            "lift_slope": b.lift_slope,
            "lift_max": b.lift_max,
            "restitution": round(mean_restitution(b), 6),
            "friction": b.friction,
            "table_solref": list(wc.table_solref()),
            "table_friction": wc.table_friction(),
        }
        out.append(
            Trajectory(
                f.times, f.pos, f.vel, f.spin, f.first_bounce_t, f.first_bounce_pos, hit_t, hit_pos,
                obs_t, obs_xyz, outlier, params,
            )
        )  # fmt: skip
    return out


def cache_key(config: DatasetConfig) -> str:
    """A short hash of the configuration (for on-disk caches)."""
    blob = json.dumps(asdict(config), sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def generate_cached(config: DatasetConfig, cache_dir: str | Path | None = None) -> list[Trajectory]:
    """`generate`, cached as .npz in `cache_dir` (default: $TMPDIR/ttbot-dataset) by `cache_key`."""
    root = Path(cache_dir or os.path.join(tempfile.gettempdir(), "ttbot-dataset"))
    path = root / f"{config.distribution}-{config.n}-{config.seed}-{cache_key(config)}.npz"
    if path.exists():
        return load(path)
    trajs = generate(config)
    root.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
    save(trajs, tmp)
    os.replace(tmp, path)
    return trajs


_ARRAYS = ("times", "pos", "vel", "spin", "bounce_pos", "hit_pos", "obs_t", "obs_xyz", "outlier")


def save(trajs: list[Trajectory], path: str | Path) -> None:
    """Write trajectories to one .npz file."""
    data: dict[str, object] = {"n": np.array(len(trajs))}
    for i, tr in enumerate(trajs):
        for name in _ARRAYS:
            data[f"{i}_{name}"] = getattr(tr, name)
        data[f"{i}_scalars"] = np.array([tr.bounce_t, tr.hit_t])
        data[f"{i}_world"] = np.array(json.dumps(tr.world))
    np.savez_compressed(path, **data)  # type: ignore[arg-type]


def load(path: str | Path) -> list[Trajectory]:
    """Read trajectories written by `save`."""
    with np.load(path) as z:
        n = int(z["n"])
        out = []
        for i in range(n):
            a = {name: z[f"{i}_{name}"] for name in _ARRAYS}
            bt, ht = z[f"{i}_scalars"]
            out.append(
                Trajectory(
                    a["times"], a["pos"], a["vel"], a["spin"], float(bt), a["bounce_pos"], float(ht),
                    a["hit_pos"], a["obs_t"], a["obs_xyz"], a["outlier"], json.loads(str(z[f"{i}_world"])),
                )
            )  # fmt: skip
    return out
