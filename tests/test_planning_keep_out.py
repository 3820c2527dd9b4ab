"""Tests of planning.keep_out: the table, floor and net keep-out boxes cover the simulated table,
floor and net, and the planner, the IK and the drivers use them."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

import robots
from planning.config import HitPlannerConfig
from planning.ik import RacketIK
from planning.keep_out import FLOOR_LAYER_M, table_keep_out, table_safety
from prediction.table import FLOOR_Z_M, NET_HEIGHT_M
from robots.safety import SafetyLayer
from sim.world import build_world
from ttbot.errors import SafetyViolation


@pytest.fixture(scope="module")
def world():  # noqa: ANN201
    return build_world()


def _geom_box(world, name: str) -> tuple[np.ndarray, np.ndarray]:  # noqa: ANN001
    """World-frame axis-aligned bounds (lo, hi) [m] of an unrotated box geom of the MuJoCo world."""
    g = mujoco.mj_name2id(world.model, mujoco.mjtObj.mjOBJ_GEOM, name)
    assert world.model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX
    np.testing.assert_allclose(world.data.geom_xmat[g].reshape(3, 3), np.eye(3), atol=1e-12)
    c, half = world.data.geom_xpos[g], world.model.geom_size[g]
    return c - half, c + half


def test_the_table_box_covers_the_simulated_table_up_to_its_surface(world) -> None:  # noqa: ANN001
    """The "table" box spans the MuJoCo table top's footprint, its top is the playing surface, and
    it reaches down to the floor."""
    box = {b.name: b for b in table_keep_out()}["table"]
    lo, hi = _geom_box(world, "table")
    np.testing.assert_allclose(box.lo[:2], lo[:2], atol=1e-9)
    np.testing.assert_allclose(box.hi, hi, atol=1e-9)
    assert box.lo[2] == FLOOR_Z_M


def test_the_net_box_holds_the_simulated_net(world) -> None:  # noqa: ANN001
    """The "net" box holds the MuJoCo net up to its top, and the floor box its layer above the floor."""
    boxes = {b.name: b for b in table_keep_out()}
    lo, hi = _geom_box(world, "net")
    net = boxes["net"]
    assert np.all(np.array(net.lo) <= lo + 1e-9) and np.all(hi <= np.array(net.hi) + 1e-9)
    assert net.hi[2] == pytest.approx(NET_HEIGHT_M)
    assert boxes["floor"].hi[2] == pytest.approx(FLOOR_Z_M + FLOOR_LAYER_M)


def test_the_planner_the_ik_and_the_drivers_default_to_these_boxes() -> None:
    """The planner's safety rules and the IK hold the table's boxes; a pose with the racket below
    the surface over the table is rejected by a safety layer of those rules."""
    spec = robots.load("kr6")
    boxes = table_keep_out()
    assert HitPlannerConfig().safety.keep_out == boxes == table_safety().keep_out
    assert RacketIK(spec).keep_out == boxes
    layer = SafetyLayer(spec, table_safety())
    q_low = spec.q_ready + np.array([0.0, 1.2, -0.7, 0.2, -0.8, -0.8])  # racket 0.19 m below the surface
    with pytest.raises(SafetyViolation, match="enters the table zone"):
        layer.check_pose(q_low)
