"""Trial statistics: Wilson intervals, percentiles, the rates of a list of outcomes."""

from __future__ import annotations

import pytest

from sim.referee import Outcome
from sim.stats import percentile, rates, wilson


def test_wilson_interval():
    """The Wilson interval brackets the rate and matches a textbook value (9/10 -> 0.596-0.982)."""
    lo, hi = wilson(9, 10)
    assert lo == pytest.approx(0.5958, abs=1e-3) and hi == pytest.approx(0.9821, abs=1e-3)
    assert wilson(0, 0) == (0.0, 1.0)
    assert wilson(10, 10)[1] == pytest.approx(1.0) and wilson(0, 10)[0] == pytest.approx(0.0, abs=1e-12)


def test_rates_leave_invalid_balls_out_and_count_every_racket_contact_as_a_hit():
    """Of 5 outcomes one is invalid: 4 counted, 3 hits (returned, hit_net, hit_out), 1 returned."""
    r = rates(list(Outcome))
    assert (r["n"], r["counted"], r[Outcome.INVALID_INCOMING]) == (5, 4, 1)
    assert r["hit_rate"] == 0.75 and r["return_rate"] == 0.25
    assert r["return_rate_ci95"] == list(wilson(1, 4))
    empty = rates([Outcome.INVALID_INCOMING])
    assert empty["counted"] == 0 and empty["hit_rate"] is None and empty["return_rate"] is None


def test_percentile_of_nothing_is_none():
    assert percentile([], 50) is None
    assert percentile([1.0, 2.0, 3.0], 50) == 2.0
