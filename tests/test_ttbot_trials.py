"""End-to-end closed-loop trials over real Zenoh sessions on loopback.

The same seed gives the same trials whether the nodes are threads of one
process, separate OS processes, or the trials are spread over workers; no
message is lost in lockstep.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from sim.launcher import launch
from ttbot.errors import ConfigError
from ttbot.trials import TrialsConfig, run_trials


def signature(result):
    """What must be identical between runs of the same seed: outcome and event times per trial."""
    return [
        (r.index, r.outcome, [(round(t, 6), k) for t, k, _ in r.events], r.commands) for r in result.records
    ]


@pytest.fixture(scope="module")
def threads_run():
    return run_trials(TrialsConfig(n=3, seed=11, camera_mode="projected"), progress=False)


def test_trials_run_over_zenoh_and_lose_nothing(threads_run):
    """A few trials run end to end: each has an outcome, nodes answered every frame, nothing is lost."""
    s = threads_run.summary
    assert s["n"] == 3 and sum(s["outcomes"].values()) == 3
    assert s["messages"]["lost"] == 0
    per_key = s["messages"]["per_key"]
    frames = sum(r.frames for r in threads_run.records)
    assert per_key["tt/camera/frames"]["published"] == frames
    assert per_key["tt/ack/planner"]["received"] == frames
    assert all(r.observations > 10 for r in threads_run.records)  # the cameras saw the ball
    json.dumps(s)  # the summary is plain JSON


def test_the_arm_swings(threads_run):
    """The planner sent commands that the safety layer accepted in every trial."""
    for r in threads_run.records:
        assert r.commands > 0
        assert r.rejected == 0


def test_same_seed_same_trials_with_node_processes(threads_run):
    """Nodes as OS processes give exactly the trials of nodes as threads."""
    procs = run_trials(TrialsConfig(n=3, seed=11, camera_mode="projected", processes=True), progress=False)
    assert signature(procs) == signature(threads_run)
    assert procs.summary["messages"]["lost"] == 0


def test_same_seed_same_trials_over_workers(threads_run):
    """Two worker processes, each with its own sessions, give the single-process statistics."""
    split = run_trials(TrialsConfig(n=3, seed=11, camera_mode="projected", workers=2), progress=False)
    assert signature(split) == signature(threads_run)
    assert split.summary["outcomes"] == threads_run.summary["outcomes"]


def test_ball_file_trials(tmp_path):
    """Trials on a ball file play its balls, with their targets."""
    from sim.ballfile import write_balls

    balls = launch("amateur", 2, 5)
    p = tmp_path / "b.jsonl"
    write_balls(p, balls)
    result = run_trials(TrialsConfig(n=5, balls=str(p), camera_mode="projected"), progress=False)
    assert result.summary["n"] == 2
    np.testing.assert_allclose(result.records[0].ball.vel, balls[0].vel)


@pytest.mark.parametrize("target", [(float("inf"), 0.0), (float("nan"), 0.0), (-0.5, 0.0), (0.9, 1.0)])
def test_a_target_off_the_opponents_half_is_refused(target):
    """The landing target must be a finite point on the opponent's half (an infinite one hung 60 s)."""
    with pytest.raises(ConfigError, match="target.*opponent's half"):
        TrialsConfig(target=target)
