"""The trials' statistics: outcomes split by the incoming ball's speed and spin bands."""

import numpy as np

from sim.ball import Ball
from sim.referee import Outcome
from ttbot.nodes.sim_node import TrialRecord
from ttbot.trial_stats import SPEED_BANDS_MPS, SPIN_BANDS_RADPS, band_label, bands


def _record(i: int, speed_mps: float, spin_radps: float, outcome: Outcome) -> TrialRecord:
    ball = Ball(
        pos=np.array([1.5, 0.0, 0.3]),
        vel=np.array([-speed_mps, 0.0, 0.0]),
        spin=np.array([0.0, spin_radps, 0.0]),
    )
    return TrialRecord(index=i, ball=ball, target=(0.9, 0.0), outcome=outcome)


def test_each_trial_counts_in_the_band_of_its_speed_and_of_its_spin():
    """A band's lower bound is in it and its upper bound in the next; invalid balls are in `n` but not
    counted; the last band has no upper bound."""
    recs = [
        _record(0, 4.0, 50.0, Outcome.RETURNED),
        _record(1, 5.0, 100.0, Outcome.HIT_OUT),  # the lower bounds: 5-7 m/s, 100-250 rad/s
        _record(2, 6.9, 249.0, Outcome.RETURNED),
        _record(3, 12.0, 700.0, Outcome.MISSED),
        _record(4, 12.0, 700.0, Outcome.INVALID_INCOMING),
    ]
    b = bands(recs)
    assert [x["band"] for x in b["speed_mps"]] == ["0-5", "5-7", "7-10", ">10"]
    assert [x["counted"] for x in b["speed_mps"]] == [1, 2, 0, 1]
    assert [x["n"] for x in b["speed_mps"]] == [1, 2, 0, 2]
    assert b["speed_mps"][1]["return_rate"] == 0.5 and b["speed_mps"][1]["outcomes"]["hit_out"] == 1
    assert b["speed_mps"][2]["return_rate"] is None
    assert [x["counted"] for x in b["spin_radps"]] == [1, 2, 0, 1]
    assert b["spin_radps"][3]["high"] is None and b["spin_radps"][3]["outcomes"]["missed"] == 1
    assert sum(x["n"] for x in b["spin_radps"]) == len(recs)


def test_band_labels():
    assert band_label(*SPEED_BANDS_MPS[0]) == "0-5" and band_label(*SPIN_BANDS_RADPS[-1]) == ">400"
