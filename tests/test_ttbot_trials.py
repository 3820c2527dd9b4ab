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


def test_realtime_trials_run_at_wall_clock_pace_and_count_what_it_cost():
    """`--realtime`: the world runs on the wall clock and never waits; the free-running nodes take up
    each new trial from its TrialInfo (the second ball is tracked and planned for too); the summary
    counts frames dropped, predictions superseded, late plans and the world's lag. Outcomes depend on
    the machine's timing, so only their bookkeeping is checked."""
    import time

    t0 = time.perf_counter()
    res = run_trials(TrialsConfig(n=2, seed=11, camera_mode="projected", realtime=True), progress=False)
    wall = time.perf_counter() - t0
    s, rt = res.summary, res.summary["realtime"]
    assert sum(s["outcomes"].values()) == 2 and s["messages"]["lost"] == 0
    sim_s = sum(r.realtime.steps for r in res.records) * 0.001
    assert wall >= sim_s  # never faster than the wall clock (slower only when it falls behind)
    assert rt["frames"] == sum(r.frames for r in res.records) > 0
    assert 0 <= rt["frames_dropped"] < rt["frames"]
    assert 0 <= rt["predictions_superseded"] <= rt["predictions"]
    for r in res.records:  # each trial's ball seen and predicted (the second after the nodes took it up)
        assert r.observations > 10 and r.realtime.predictions > 10
    assert sum(r.commands for r in res.records) > 0  # and swung at (whether each ball is depends on load)
    assert rt["world_lag_ms_p99"] is not None and rt["world_lag_ms_max"] >= rt["world_lag_ms_p50"] >= 0
    for r in res.records:  # each command's latency split at its frame's prediction: the legs add up
        legs = zip(r.realtime.obs_to_prediction_ms, r.realtime.prediction_to_command_ms, strict=True)
        for a, b in legs:
            assert a >= 0 and b >= 0 and min(abs(a + b - c) for c in r.obs_to_command_ms) < 1e-6
    assert sum(len(r.realtime.prediction_to_command_ms) for r in res.records) > 0
    assert rt["prediction_to_command_ms_p50"] > 0 and rt["command_plan_ms_p50"] > 0
    json.dumps(s)


@pytest.mark.parametrize("target", [(float("inf"), 0.0), (float("nan"), 0.0), (-0.5, 0.0), (0.9, 1.0)])
def test_a_target_off_the_opponents_half_is_refused(target):
    """The landing target must be a finite point on the opponent's half (an infinite one hung 60 s)."""
    with pytest.raises(ConfigError, match="target.*opponent's half"):
        TrialsConfig(target=target)
