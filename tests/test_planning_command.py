"""Tests of `ttbot bench plan` (ttbot.commands.planning)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ttbot.cli import main


def test_bench_plan_prints_its_figures(capsys: pytest.CaptureFixture[str]) -> None:
    """Two launched balls give one JSON object with the benchmark's figures, consistent rates, and no
    plan the safety layer rejects."""
    assert main(["bench", "plan", "--n", "2", "--seed", "1", "--lead-s", "0.4", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("plan_ms_p50", "plan_ms_p99", "feasible_rate", "reachable_rate", "aim_error_m_median"):
        assert key in out
    assert 0.0 <= out["reachable_rate"] <= 1.0
    assert out["safety_layer_rejections"] == 0
    assert out["target"] == [0.9, 0.0]


def test_bench_plan_rejects_a_bad_target(capsys: pytest.CaptureFixture[str]) -> None:
    """A target on the robot's half is a one-line error, exit code 2."""
    assert main(["bench", "plan", "--n", "1", "--target=-0.5,0"]) == 2
    assert "opponent's half" in capsys.readouterr().err


def test_the_bench_sees_a_launched_ball_from_the_far_pair_on_as_the_trials_rig_does() -> None:
    """With the trials' rig (a pair over each half) a ball from the opponent's side is in view from
    its launch and on, without a gap at the net, until it has crossed the robot's half; the robot's
    pair alone first sees it near the net."""
    from perception.rig import bundled_rig_path, load_rig
    from sim.flight import fly
    from sim.launcher import launch
    from ttbot.commands.planning import _visible_from
    from ttbot.trials import TrialsConfig

    flight = fly(launch("amateur", 1, 0)[0], duration_s=1.6, sample_dt_s=0.002, stop_at="dead")
    full = load_rig(TrialsConfig().rig_file())
    t0, t1 = _visible_from(flight, full, 1.0 / full.trigger_hz)
    p0, p1 = _visible_from(flight, load_rig(bundled_rig_path("default")), 1.0 / full.trigger_hz)
    x_at = lambda t: float(np.interp(t, flight.times, flight.pos[:, 0]))  # noqa: E731
    assert x_at(t0) > 1.0 and x_at(p0) < 0.3  # the far pair sees the launch; the robot's pair the net
    assert t1 == pytest.approx(p1) and x_at(t1) < -1.0
