"""Tests of planning.region: the hitting region sampled from the arm's model."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import robots
from planning.region import RELAX_GAIN_S, RegionConfig, compute_region, hitting_region
from ttbot.errors import ConfigError

SMALL = RegionConfig(samples=40_000, refine_seeds=False)
COARSE = RegionConfig(samples=40_000, cell_m=0.15)  # refined, in half a second


@pytest.fixture(scope="module")
def spec() -> robots.RobotSpec:
    return robots.load("kr6")


def test_region_holds_the_ready_racket_and_not_the_far_table(spec: robots.RobotSpec) -> None:
    """The racket centre of the ready pose lies in the region; points over the opponent's half, far
    to the side or below the table do not."""
    import pinocchio as pin

    region = hitting_region(spec)
    model, data, fid = robots.pinocchio_model(spec)
    pin.framesForwardKinematics(model, data, spec.q_ready)
    assert region.contains(data.oMf[fid].translation)[0]
    assert not region.contains(np.array([[0.5, 0.0, 0.3], [-1.6, 2.0, 0.3], [-1.6, 0.0, -0.2]])).any()


def test_seeds_reach_their_cells(spec: robots.RobotSpec) -> None:
    """Each sampled cell's seed puts the racket centre inside that cell (cells filled by closing
    borrow a neighbour's seed: within two cells)."""
    import pinocchio as pin

    region = compute_region(spec, SMALL)
    model, data, fid = robots.pinocchio_model(spec)
    cells = np.argwhere(region.occupied)
    rng = np.random.default_rng(0)
    for i, j, k in cells[rng.choice(len(cells), 50, replace=False)]:
        pin.framesForwardKinematics(model, data, region.seeds[i, j, k])
        p = data.oMf[fid].translation
        centre = region.lo + (np.array([i, j, k]) + 0.5) * region.cell
        assert np.max(np.abs(p - centre)) <= 2.5 * region.cell
        assert data.oMf[fid].rotation[0, 2] >= np.cos(SMALL.max_normal_angle_rad) - 1e-9


def test_refined_seeds_put_the_racket_at_the_cell_centre_facing_the_seed_normal(
    spec: robots.RobotSpec,
) -> None:
    """Refined seeds place the racket centre at their cell's centre with the blade along
    `seed_normal`, within the IK's tolerances; the cells' samples are kept beside them, and travel
    times are those of the refined seeds."""
    import pinocchio as pin

    region = compute_region(spec, COARSE)
    raw = compute_region(spec, dataclasses.replace(COARSE, refine_seeds=False))
    assert np.array_equal(region.occupied, raw.occupied)
    assert np.allclose(np.nan_to_num(region.sampled), np.nan_to_num(raw.seeds))
    model, data, fid = robots.pinocchio_model(spec)
    normal = np.array(COARSE.seed_normal) / np.linalg.norm(COARSE.seed_normal)
    cells = np.argwhere(region.occupied)
    refined = 0
    for i, j, k in cells:
        q = region.seeds[i, j, k]
        assert region.travel_s[i, j, k] == pytest.approx(np.max(np.abs(q - spec.q_ready) / spec.dq_max))
        if np.array_equal(q, region.sampled[i, j, k]):
            continue  # the IK did not reach this cell's centre: the sample stays
        refined += 1
        pin.framesForwardKinematics(model, data, q)
        centre = region.lo + (np.array([i, j, k]) + 0.5) * region.cell
        assert np.linalg.norm(data.oMf[fid].translation - centre) < 1e-3
        assert np.arccos(min(1.0, data.oMf[fid].rotation[:, 2] @ normal)) < 3e-3
        assert np.all(q >= spec.q_min) and np.all(q <= spec.q_max)
    assert refined >= 0.6 * len(cells)


def test_relaxed_seeds_need_no_more_travel_than_the_refined_ones(spec: robots.RobotSpec) -> None:
    """The relaxation only ever replaces a cell's seed by one that needs `RELAX_GAIN_S` less travel
    from the ready pose (a refinement that ended in a far posture, taken over from a neighbour): on
    the coarse grid it lowers some cells' travel by tenths of a second and raises none."""
    relaxed = compute_region(spec, COARSE)
    plain = compute_region(spec, dataclasses.replace(COARSE, relax_sweeps=0))
    assert np.array_equal(relaxed.occupied, plain.occupied)
    occ = relaxed.occupied
    gain = plain.travel_s[occ] - relaxed.travel_s[occ]
    changed = ~np.all(np.isclose(relaxed.seeds[occ], plain.seeds[occ]), axis=1)
    assert np.all(gain[changed] >= RELAX_GAIN_S) and np.all(gain[~changed] == 0.0)
    assert changed.sum() >= 0.05 * occ.sum() and gain.max() > 0.2


def test_region_cache_round_trip(spec: robots.RobotSpec, tmp_path, monkeypatch) -> None:  # noqa: ANN001
    """A cached region reads back equal to the computed one, and its arrays are read-only."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    a = hitting_region(spec, SMALL)
    assert list(tmp_path.rglob("region-*.npz"))
    b = hitting_region(spec, SMALL)
    assert np.array_equal(a.occupied, b.occupied)
    assert np.allclose(np.nan_to_num(a.seeds), np.nan_to_num(b.seeds))
    assert np.allclose(np.nan_to_num(a.sampled), np.nan_to_num(b.sampled))
    with pytest.raises(ValueError):
        b.occupied[0, 0, 0] = True


def test_region_config_validates() -> None:
    """Too few samples is a configuration error naming the field."""
    with pytest.raises(ConfigError, match="samples"):
        RegionConfig(samples=10)
    with pytest.raises(ConfigError, match="seed_normal"):
        RegionConfig(seed_normal=(0.0, 0.0, 0.0))
