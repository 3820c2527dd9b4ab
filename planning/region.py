"""The arm's hitting region: where the racket centre can be with the blade facing the opponent.

The region is precomputed from the robot model, not assumed: configurations are drawn, half
uniformly within the joint limits (shrunk by `joint_margin_rad`), half around the ready pose; the
racket frame is placed in the world frame by the arm's forward kinematics
(`robots.kinematics.ArmKinematics.racket_poses`, Pinocchio), and those kept whose
blade normal (racket z axis) points toward the opponent (n . e_x >= cos `max_normal_angle_rad`)
with the racket centre above the table surface by `min_height_m`. Their racket centres fill a voxel
grid of `cell_m` cells over a box in front of the arm; the cells random sampling missed inside the
reached volume are filled by a morphological closing. For each occupied cell the region keeps a
seed configuration for the IK: the one of least joint travel from the ready pose, counted in time
at full speed (max_j |q_j - q_ready,j| / dq_max,j [s]), with that travel time and the seed's margin
to the joint limits [rad].

That sample's blade may face anywhere within `max_normal_angle_rad` of +x, so it is then refined
(`refine_seeds`): the racket IK (`planning.ik.RacketIK`, its posture pulled toward the ready pose)
puts the racket centre at the cell's centre with the blade normal of a typical return,
`seed_normal`, starting from the sample, else from a neighbour cell's refined seed (cells taken in
order of travel, so the refinement spreads outward from the ready pose). A refined seed is a few
centimetres and a few degrees from a real hit pose, so the planner's IK from it converges in a few
steps; the cells the IK does not reach keep the sample. A refinement can end in a far posture (a
flipped wrist) beside cells whose seeds do not, an isolated peak of travel that would make the
planner's reach check drop the cell and its IK start far away; `relax_sweeps` sweeps then give such a
cell the IK's solution from a neighbour's seed wherever that needs clearly less travel (`_relax`; on
the KR 6's region the cells needing more than 0.3 s go from 3134 to 1779 of 12 516). The sample is
kept beside the final seed (`sampled`): a second IK start, for hit poses the seed's posture cannot
reach. Travel times and margins are those of the final seeds, so the planner's reach estimates are
those of poses it would really swing to.

Building takes about 25 seconds for the default 400 000 samples (12 without the relaxation); the
result is cached as a `.npz` under the user's cache directory ($XDG_CACHE_HOME or ~/.cache,
`ttbot/planning/`), keyed by a hash of the robot's URDF, limits, base pose and the region's settings.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robots.kinematics import ArmKinematics
from robots.spec import RobotSpec
from ttbot.config import check, check_positive, check_range

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, kw_only=True)
class RegionConfig:
    """How the hitting region is sampled.

    Attributes:
        samples: configurations drawn [-].
        seed: random seed of the draw [-].
        cell_m: voxel edge [m].
        lo_m, hi_m: corners of the box the grid covers, world frame [m] (from just in front of the
            arm's base, x = -2.1 m for the KR 6, to over the table's end).
        max_normal_angle_rad: largest angle between the blade normal and +x (toward the opponent) [rad].
        min_height_m: lowest racket-centre height above the playing surface [m].
        joint_margin_rad: sampled configurations keep this far from every position limit [rad].
        fill_holes: fill the cells the sampling missed inside the reached volume (morphological closing).
        ready_spread_rad: standard deviation of the half of the samples drawn around the ready pose [rad].
        refine_seeds: refine each cell's seed to the cell centre and `seed_normal` (module docstring).
        relax_sweeps: after the refinement, sweeps in which a cell whose seed needs clearly more travel
            than a neighbour's takes the IK's solution from that neighbour's seed where it needs less
            (`_relax`: a refinement can end in a far posture, a flipped wrist, beside cells that do
            not) [-] (0: none).
        seed_normal: blade normal of the refined seeds, world frame [-] (normalised): toward the
            opponent, 12 degrees up, the mean normal of the planning bench's returns to (0.9, 0) m.
    """

    samples: int = 400_000
    seed: int = 0
    cell_m: float = 0.05
    lo_m: tuple[float, float, float] = (-1.95, -1.2, 0.0)
    hi_m: tuple[float, float, float] = (-0.8, 1.2, 1.2)
    max_normal_angle_rad: float = 1.2
    min_height_m: float = 0.05
    joint_margin_rad: float = 0.05
    fill_holes: bool = True
    ready_spread_rad: float = 0.7
    refine_seeds: bool = True
    relax_sweeps: int = 2
    seed_normal: tuple[float, float, float] = (0.978, 0.0, 0.208)

    def __post_init__(self) -> None:
        check_positive(self, "cell_m", "max_normal_angle_rad")
        n = np.asarray(self.seed_normal, dtype=np.float64)
        check(n.shape == (3,) and bool(np.all(np.isfinite(n))) and float(n @ n) > 0, self, "seed_normal",
              "a non-zero (x, y, z)", self.seed_normal)  # fmt: skip
        check(self.samples >= 1000, self, "samples", ">= 1000", self.samples)
        check_range(self, "max_normal_angle_rad", 0.05, 3.1416)
        check_range(self, "joint_margin_rad", 0.0, 0.5)
        check_range(self, "relax_sweeps", 0, 10)
        check(
            all(a < b for a, b in zip(self.lo_m, self.hi_m, strict=True)),
            self,
            "lo_m",
            "below hi_m",
            self.lo_m,
        )


class HittingRegion:
    """A voxel grid of racket-centre positions the arm reaches with the blade facing the opponent.

    Attributes:
        lo: grid origin (x, y, z) [m]. cell: voxel edge [m]. shape: cells along x, y, z.
        occupied: (X, Y, Z) bool. seeds: (X, Y, Z, nq) seed configurations [rad] (NaN where empty).
        travel_s: (X, Y, Z) travel time of the seed from the ready pose at full speed [s] (inf if empty).
        margin: (X, Y, Z) seed's smallest distance to a joint limit [rad] (0 if empty).
        sampled: (X, Y, Z, nq) the cell's sampled configuration the seed was refined from [rad] (the
            seeds themselves when they were not refined).
    """

    def __init__(
        self,
        lo: FloatArray,
        cell: float,
        occupied: NDArray[np.bool_],
        seeds: FloatArray,
        travel_s: FloatArray,
        margin: FloatArray,
        sampled: FloatArray | None = None,
    ) -> None:
        self.lo = np.array(lo, dtype=np.float64)
        self.cell = float(cell)
        self.occupied = np.array(occupied, dtype=bool)
        self.seeds = np.array(seeds, dtype=np.float64)
        self.travel_s = np.array(travel_s, dtype=np.float64)
        self.margin = np.array(margin, dtype=np.float64)
        self.sampled = self.seeds if sampled is None else np.array(sampled, dtype=np.float64)
        for a in (self.lo, self.occupied, self.seeds, self.travel_s, self.margin, self.sampled):
            a.setflags(write=False)
        self.shape = self.occupied.shape

    def index(self, points: ArrayLike) -> tuple[NDArray[np.intp], NDArray[np.bool_]]:
        """Voxel indices (N, 3) of `points` (N, 3) [m] and whether each lies inside the grid."""
        p = np.atleast_2d(np.asarray(points, dtype=np.float64))
        idx = np.floor((p - self.lo) / self.cell).astype(np.intp)
        inside = np.all((idx >= 0) & (idx < np.array(self.shape)), axis=1) & np.all(np.isfinite(p), axis=1)
        return np.where(inside[:, None], idx, 0), inside

    def contains(self, points: ArrayLike) -> NDArray[np.bool_]:
        """Whether each point (N, 3) [m] lies in an occupied cell."""
        idx, inside = self.index(points)
        return inside & self.occupied[idx[:, 0], idx[:, 1], idx[:, 2]]

    def seed(self, point: ArrayLike) -> FloatArray | None:
        """The seed configuration [rad] of the cell holding `point` [m], or None if it is not reachable."""
        idx, inside = self.index(point)
        i, j, k = idx[0]
        if not inside[0] or not self.occupied[i, j, k]:
            return None
        return self.seeds[i, j, k].copy()

    @property
    def bounds(self) -> tuple[FloatArray, FloatArray]:
        """Smallest box (lo, hi) [m] holding every occupied cell."""
        idx = np.argwhere(self.occupied)
        return self.lo + idx.min(axis=0) * self.cell, self.lo + (idx.max(axis=0) + 1) * self.cell


def _key(spec: RobotSpec, config: RegionConfig) -> str:
    h = hashlib.sha256()
    h.update(spec.urdf_path.read_bytes())
    for a in (spec.q_min, spec.q_max, spec.dq_max, spec.q_ready, spec.base_pose):
        h.update(np.ascontiguousarray(a).tobytes())
    h.update(repr(sorted(asdict(config).items())).encode())
    if config.refine_seeds:
        from planning.ik import IKConfig

        h.update(repr(IKConfig(posture_iterations=REFINE_POSTURE_ITERATIONS)).encode())
    h.update(b"region-v3")
    return h.hexdigest()[:16]


def cache_dir() -> Path:
    """Where regions are cached: $XDG_CACHE_HOME/ttbot/planning (default ~/.cache/ttbot/planning)."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "ttbot" / "planning"


def compute_region(spec: RobotSpec, config: RegionConfig | None = None) -> HittingRegion:
    """Sample the region of `spec` (see the module docstring); no cache."""
    cfg = config or RegionConfig()
    rng = np.random.default_rng(cfg.seed)
    lo_q, hi_q = spec.q_min + cfg.joint_margin_rad, spec.q_max - cfg.joint_margin_rad
    # half uniform within the limits (the region's extent), half around the ready pose (seeds that
    # need little motion, where the arm plays most)
    half = cfg.samples // 2
    near = np.clip(
        spec.q_ready + rng.normal(0.0, cfg.ready_spread_rad, (cfg.samples - half, spec.nq)), lo_q, hi_q
    )
    qs = np.vstack([rng.uniform(lo_q, hi_q, (half, spec.nq)), near])
    pos, rot = ArmKinematics(spec).racket_poses(qs)
    nx = rot[:, 0, 2]  # the blade normal's x
    lo, cell = np.array(cfg.lo_m), cfg.cell_m
    shape = tuple(int(v) for v in np.ceil((np.array(cfg.hi_m) - lo) / cell - 1e-9))
    idx = np.floor((pos - lo) / cell).astype(np.intp)
    keep = (
        (nx >= np.cos(cfg.max_normal_angle_rad))
        & (pos[:, 2] >= cfg.min_height_m)
        & np.all((idx >= 0) & (idx < np.array(shape)), axis=1)
    )
    qs, idx = qs[keep], idx[keep]
    travel, margin = _travel_and_margin(spec, qs)
    flat = np.ravel_multi_index(idx.T, shape)
    # per cell, the sample of least travel: sort by (cell, travel) and take each cell's first
    order = np.lexsort((travel, flat))
    first = order[np.concatenate([[True], flat[order][1:] != flat[order][:-1]])] if order.size else order
    occupied = np.zeros(shape, dtype=bool)
    seeds = np.full((*shape, spec.nq), np.nan)
    travel_s = np.full(shape, np.inf)
    marg = np.zeros(shape)
    cells = np.unravel_index(flat[first], shape)
    occupied[cells] = True
    seeds[cells] = qs[first]
    travel_s[cells] = travel[first]
    marg[cells] = margin[first]
    if cfg.fill_holes:
        occupied, seeds, travel_s, marg = _close(occupied, seeds, travel_s, marg)
    sampled = seeds
    if cfg.refine_seeds:
        seeds = _refine(spec, cfg, lo, occupied, sampled, travel_s)
        if cfg.relax_sweeps:
            seeds = _relax(spec, cfg, lo, occupied, seeds)
        travel, margin = _travel_and_margin(spec, seeds)
        travel_s, marg = np.where(occupied, travel, np.inf), np.where(occupied, margin, 0.0)
    return HittingRegion(lo, cell, occupied, seeds, travel_s, marg, sampled)


def _travel_and_margin(spec: RobotSpec, qs: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Per configuration (..., nq): the travel from the ready pose at full speed [s] and the smallest
    margin to a joint limit [rad]."""
    travel = np.max(np.abs(qs - spec.q_ready) / spec.dq_max, axis=-1)
    return travel, np.min(np.minimum(qs - spec.q_min, spec.q_max - qs), axis=-1)


REFINE_POSTURE_ITERATIONS = 3  # the refinement's IK pulls the free rotation toward the ready pose
_NEIGHBOURS = ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1))


def _neighbours(cell: NDArray[np.intp], mask: NDArray[np.bool_]) -> list[tuple[int, ...]]:
    """The face neighbours of `cell` (i, j, k) inside the grid where `mask` is True."""
    shape = np.array(mask.shape)
    near = (cell + d for d in _NEIGHBOURS)
    return [tuple(int(v) for v in n) for n in near if np.all((n >= 0) & (n < shape)) and mask[tuple(n)]]


def _refine(
    spec: RobotSpec, cfg: RegionConfig, lo: FloatArray, occupied: NDArray[np.bool_], seeds: FloatArray,
    travel_s: FloatArray,
) -> FloatArray:  # fmt: skip
    """Seeds refined to each cell's centre and `cfg.seed_normal` (see the module docstring)."""
    from planning.ik import IKConfig, RacketIK

    ik = RacketIK(spec, IKConfig(posture_iterations=REFINE_POSTURE_ITERATIONS))
    normal = np.asarray(cfg.seed_normal, dtype=np.float64)
    out = seeds.copy()
    done = np.zeros(occupied.shape, dtype=bool)
    cells = np.argwhere(occupied)
    cells = cells[np.argsort(travel_s[tuple(cells.T)], kind="stable")]
    for first in (True, False):  # the samples, then the cells left from refined neighbours
        for cell in cells:
            i, j, k = cell
            if done[i, j, k]:
                continue
            if first:
                starts = [seeds[i, j, k]]
            else:
                starts = [out[n] for n in _neighbours(cell, done)]
            centre = lo + (cell + 0.5) * cfg.cell_m
            for q in starts[:3]:
                sol = ik.solve_pose(centre, normal, q)
                if sol.reached:
                    out[i, j, k], done[i, j, k] = sol.q, True
                    break
    return out


RELAX_GAIN_S = 0.02  # a neighbour's seed is tried when it needs this much less travel [s]


def _relax(
    spec: RobotSpec, cfg: RegionConfig, lo: FloatArray, occupied: NDArray[np.bool_], seeds: FloatArray
) -> FloatArray:
    """The refined `seeds` with each cell's seed replaced, over `cfg.relax_sweeps` sweeps in order of
    travel, by the IK's solution (cell centre, `seed_normal`) from a neighbour's seed whose travel is
    `RELAX_GAIN_S` less, wherever that solution needs at least `RELAX_GAIN_S` less travel than the
    cell's own seed: the travel field then has no isolated peaks, so that neither the planner's reach
    check nor its IK start from a far posture where a near one reaches the same cell."""
    from planning.ik import IKConfig, RacketIK

    ik = RacketIK(spec, IKConfig(posture_iterations=REFINE_POSTURE_ITERATIONS))
    normal = np.asarray(cfg.seed_normal, dtype=np.float64)
    out = seeds.copy()
    travel = np.where(occupied, _travel_and_margin(spec, out)[0], np.inf)
    for _ in range(cfg.relax_sweeps):
        changed = 0
        cells = np.argwhere(occupied)
        for cell in cells[np.argsort(travel[tuple(cells.T)], kind="stable")]:
            here = float(travel[tuple(cell)])
            lower = (n for n in _neighbours(cell, occupied) if travel[n] < here - RELAX_GAIN_S)
            near = sorted(lower, key=lambda n: travel[n])
            centre = lo + (cell + 0.5) * cfg.cell_m
            for n in near[:2]:
                sol = ik.solve_pose(centre, normal, out[n])
                t_sol = float(_travel_and_margin(spec, sol.q)[0])
                if sol.reached and t_sol < here - RELAX_GAIN_S:
                    out[tuple(cell)], travel[tuple(cell)] = sol.q, t_sol
                    changed += 1
                    break
        if not changed:
            break
    return out


def _close(
    occupied: NDArray[np.bool_], seeds: FloatArray, travel_s: FloatArray, margin: FloatArray
) -> tuple[NDArray[np.bool_], FloatArray, FloatArray, FloatArray]:
    """Fill the cells random sampling missed inside the reached volume (a morphological closing with a
    3x3x3 cube); a filled cell borrows the seed of its nearest sampled cell."""
    from scipy import ndimage

    closed = ndimage.binary_closing(occupied, structure=np.ones((3, 3, 3), dtype=bool)) | occupied
    _, near = ndimage.distance_transform_edt(~occupied, return_indices=True)
    i, j, k = near
    return (
        closed,
        np.where(closed[..., None], seeds[i, j, k], np.nan),
        np.where(closed, travel_s[i, j, k], np.inf),
        np.where(closed, margin[i, j, k], 0.0),
    )


def hitting_region(
    spec: RobotSpec, config: RegionConfig | None = None, *, cache: bool = True
) -> HittingRegion:
    """The hitting region of `spec`, read from the cache when present, else computed (and cached)."""
    cfg = config or RegionConfig()
    path = cache_dir() / f"region-{spec.name}-{_key(spec, cfg)}.npz"
    if cache and path.exists():
        try:
            with np.load(path) as f:
                return HittingRegion(
                    f["lo"], float(f["cell"]), f["occupied"], f["seeds"], f["travel_s"], f["margin"],
                    f["sampled"],
                )  # fmt: skip
        except (OSError, KeyError, ValueError):
            pass  # a damaged cache file is recomputed
    region = compute_region(spec, cfg)
    if cache:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
            np.savez_compressed(
                tmp,
                lo=region.lo,
                cell=region.cell,
                occupied=region.occupied,
                seeds=region.seeds,
                sampled=region.sampled,
                travel_s=region.travel_s,
                margin=region.margin,
            )
            os.replace(tmp, path)
        except OSError:
            pass  # a read-only cache only costs the recomputation
    return region
