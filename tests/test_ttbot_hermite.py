"""Tests of ttbot.hermite: the cubic Hermite curve and its rate."""

from __future__ import annotations

import numpy as np
import pytest

from ttbot.hermite import hermite, hermite_rate


def test_hermite_meets_the_end_states() -> None:
    """At u = 0 and u = 1 the curve is at the end positions and moves at the end velocities."""
    p0, v0, p1, v1, h = 0.3, -1.2, 0.8, 2.5, 0.04
    assert hermite(0.0, h, p0, v0, p1, v1) == p0 and hermite(1.0, h, p0, v0, p1, v1) == p1
    assert hermite_rate(0.0, h, p0, v0, p1, v1) == pytest.approx(v0)
    assert hermite_rate(1.0, h, p0, v0, p1, v1) == pytest.approx(v1)


def test_hermite_reproduces_any_cubic() -> None:
    """For random cubics x(t) over random steps, the curve of the end values and slopes is x itself,
    and its rate is x' (arrays of coefficients at once)."""
    rng = np.random.default_rng(0)
    c = rng.normal(size=(4, 20))  # x(t) = c0 + c1 t + c2 t^2 + c3 t^3, per column
    h = rng.uniform(0.001, 0.5, 20)

    def x(t: np.ndarray) -> np.ndarray:
        return c[0] + c[1] * t + c[2] * t**2 + c[3] * t**3

    def dx(t: np.ndarray) -> np.ndarray:
        return c[1] + 2 * c[2] * t + 3 * c[3] * t**2

    zero = np.zeros(20)
    for u in rng.uniform(0.0, 1.0, 10):
        got = hermite(u, h, x(zero), dx(zero), x(h), dx(h))
        np.testing.assert_allclose(got, x(u * h), atol=1e-12)
        np.testing.assert_allclose(hermite_rate(u, h, x(zero), dx(zero), x(h), dx(h)), dx(u * h), atol=1e-9)
