"""Statistics of trial outcomes: rates with 95 % Wilson score intervals, and percentiles.

A trial's outcome is a `sim.referee.Outcome`. `invalid_incoming` trials are counted but left out
of the rates (DESIGN.md "Trials and their outcome"); a hit is any racket contact
(`sim.referee.HIT_OUTCOMES`: `returned`, `hit_net`, `hit_out`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from sim.referee import HIT_OUTCOMES, Outcome

Z95 = 1.959964  # the standard normal's 97.5 % quantile


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """95 % Wilson score interval of a rate k / n ((0, 1) when n = 0)."""
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (max(0.0, centre - half), min(1.0, centre + half))


def percentile(values: Sequence[float], q: float) -> float | None:
    """The q-th percentile of `values`, None when there are none."""
    return float(np.percentile(values, q)) if len(values) else None


def rates(outcomes: Sequence[Outcome]) -> dict[str, Any]:
    """Counts, hit and return rates (None without a counted trial) and their Wilson intervals."""
    counted = [o for o in outcomes if o != Outcome.INVALID_INCOMING]
    n = len(counted)
    hits = sum(o in HIT_OUTCOMES for o in counted)
    returned = sum(o == Outcome.RETURNED for o in counted)
    return {
        "n": len(outcomes),
        "counted": n,
        Outcome.INVALID_INCOMING.value: len(outcomes) - n,
        "hit_rate": hits / n if n else None,
        "return_rate": returned / n if n else None,
        "hit_rate_ci95": list(wilson(hits, n)),
        "return_rate_ci95": list(wilson(returned, n)),
    }
