"""The launcher's named distributions give seeded, legal incoming balls of the promised kind."""

from __future__ import annotations

import numpy as np
import pytest

from sim.flight import fly
from sim.launcher import DISTRIBUTIONS, launch
from sim.referee import EventKind
from ttbot.errors import ConfigError


@pytest.mark.parametrize("name", sorted(DISTRIBUTIONS))
def test_balls_leave_toward_the_robot_and_bounce_on_its_half(name):
    """Every ball flies toward the robot (vx < 0), within the distribution's speed and spin, and in the
    arm-free world its first contact is a bounce on the robot's half; a serve's is a bounce on the
    server's half, its second one on the robot's, no net between."""
    dist = DISTRIBUTIONS[name]
    for ball in launch(name, 4, seed=7):
        assert ball.vel[0] < 0
        assert dist.speed_mps[0] - 1e-9 <= ball.speed <= dist.speed_mps[1] + 1e-9
        assert ball.spin_rate <= dist.spin_radps[1] + 1e-9
        kinds = [e.kind for e in fly(ball, stop_at="dead").events]
        if dist.serve:
            assert kinds[:2] == [EventKind.BOUNCE_OPPONENT, EventKind.BOUNCE_ROBOT]
        else:
            assert kinds[0] == EventKind.BOUNCE_ROBOT


def test_same_seed_same_balls_other_seed_other_balls():
    """The launcher is a pure function of (distribution, n, seed)."""
    a, b, c = launch("amateur", 3, 1), launch("amateur", 3, 1), launch("amateur", 3, 2)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.vel, y.vel)
        np.testing.assert_array_equal(x.spin, y.spin)
    assert not np.allclose(a[0].vel, c[0].vel)


def test_spin_types_point_the_right_way():
    """Topspin is z x d (spin_y < 0 for a ball toward -x), backspin the opposite, sidespin about z."""
    for ball in launch("topspin", 3, 3):
        assert ball.spin[1] < 0 and ball.spin_type == "topspin"
    for ball in launch("backspin", 3, 3):
        assert ball.spin[1] > 0 and ball.spin_type == "backspin"


def test_unknown_distribution_lists_the_known_ones():
    """An unknown name is an error that lists the known names."""
    with pytest.raises(ConfigError, match="amateur"):
        launch("pro", 1, 0)
