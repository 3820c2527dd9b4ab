"""Tests of sim.faults: the faults a trial injects, drawn from its seed, counted, and never a limit
broken or a NaN to an actuator."""

from __future__ import annotations

import numpy as np
import pytest

import perception.rig
import robots
from sim.faults import Faults, TrialFaults
from sim.launcher import launch
from sim.trial import TrialConfig, TrialWorld
from ttbot.errors import ConfigError
from ttbot.loss import LossModel
from ttbot.transport import Bus, open_session
from ttbot.trials import TrialsConfig, run_trials

SPEC = robots.load("kr6")
RIG = perception.rig.load_rig(None)


def test_faults_parse_from_their_command_line_names():
    f = Faults.parse(["frame_drop=0.1", "blind=0.2", "outliers=0.05", "delay=20", "torque_noise=0.01"])
    assert (f.frame_drop, f.blind_s, f.outliers, f.delay_ms, f.torque_noise) == (0.1, 0.2, 0.05, 20.0, 0.01)
    assert f.any and not Faults().any
    assert Faults.parse([f"{k}={v}" for k, v in f.as_dict().items()]) == f


@pytest.mark.parametrize(
    "item, message",
    [
        ("frame_drop", "NAME=VALUE"),
        ("smoke=1", "NAME=VALUE"),
        ("frame_drop=lots", "not a number"),
        ("frame_drop=inf", "finite"),
        ("frame_drop=1.5", "frame_drop"),
        ("restart=referee", "restart a node"),
        ("loss=0.9", "loss"),
    ],
)
def test_a_bad_fault_is_one_config_error(item, message):
    with pytest.raises(ConfigError, match=message):
        Faults.parse([item])


def test_a_trials_faults_come_from_its_seed_and_are_counted():
    """The same seed draws the same blind camera, window and losses; the blind camera alone is blind,
    and only inside its window."""
    faults = Faults(frame_drop=0.2, blind_s=0.1)
    a, b = (TrialFaults.draw(faults, 7, RIG.names) for _ in range(2))
    assert (a.blind_camera, a.blind_window_s) == (b.blind_camera, b.blind_window_s)
    times = np.arange(0.0, 0.6, 0.005)
    seen = [[a.lost(c, t) for c in RIG.names] for t in times]
    assert seen == [[b.lost(c, t) for c in RIG.names] for t in times]
    lo, hi = a.blind_window_s
    blind = RIG.names.index(a.blind_camera)
    inside = [row for t, row in zip(times, seen, strict=True) if lo <= t < hi]
    assert inside and all(row[blind] for row in inside)
    assert a.counts.blind_frames == len(inside) and 0 < a.counts.frames_dropped < 2 * len(times)


def test_the_world_loses_images_shows_false_balls_and_keeps_torques_within_limits():
    ball = launch("amateur", 1, 3)[0]
    lost = TrialWorld(SPEC, RIG, "projected", TrialConfig(faults=Faults(frame_drop=1.0)))
    lost.reset(ball, 5)
    assert all(px is None for px in lost.trigger().pixels.values())
    assert lost.faults.counts.frames_dropped == len(RIG.names)

    false = TrialWorld(SPEC, RIG, "projected", TrialConfig(faults=Faults(outliers=1.0)))
    clean = TrialWorld(SPEC, RIG, "projected")
    for w in (false, clean):
        w.reset(ball, 5)
    far = []
    for _ in range(80):  # the ball comes into the cameras' view of the robot's half
        shown, truth = false.trigger().pixels, clean.cameras.truth(clean.ball().pos)
        far += [np.hypot(*np.subtract(shown[c], truth[c])) > 20 for c in RIG.names if shown[c] and truth[c]]
        false.advance()
        clean.advance()
    assert len(far) > 10 and all(far)

    noisy = TrialWorld(SPEC, RIG, "projected", TrialConfig(faults=Faults(torque_noise=0.5)))
    noisy.reset(ball, 5)
    for _ in range(50):
        noisy.step()
        tau = noisy.world.data.ctrl[noisy.driver._act]
        assert np.all(np.isfinite(tau)) and np.all(np.abs(tau) <= SPEC.tau_max + 1e-9)
    assert noisy.faults.counts.torque_steps == 50
    assert noisy.beyond_limits_steps == 0  # the joints stay inside their ranges, and it is counted:
    q = SPEC.q_ready.copy()
    q[0] = SPEC.q_max[0] + 0.05
    noisy.driver.set_state(q)
    noisy.step()
    assert noisy.beyond_limits_steps == 1


def test_trials_with_faults_count_them_and_stay_deterministic():
    """Two runs of one seed with faults give the same trials, and the summary says what was injected."""
    config = TrialsConfig(n=2, seed=4, camera_mode="projected", faults=Faults(frame_drop=0.2, outliers=0.05))
    runs = [run_trials(config, progress=False) for _ in range(2)]
    sig = [[(r.outcome, r.commands, r.faults) for r in run.records] for run in runs]
    assert sig[0] == sig[1]
    f = runs[0].summary["faults"]
    assert f["frame_drop"] == 0.2 and f["injected"]["frames_dropped"] > 0 and f["injected"]["outliers"] > 0
    assert sum(runs[0].summary["outcomes"].values()) == 2


def test_message_loss_is_drawn_alike_everywhere_at_its_rate():
    """Two loss models of one seed lose the same messages (the simulator relies on it to know which of
    its frames no node will answer); the share lost is the probability; another seed loses others."""
    keys = [
        (f"tt/ball/{k}", trial, seq)
        for k in ("observation", "prediction")
        for trial in range(5)
        for seq in range(500)
    ]
    a, b, other = LossModel(0.1, 3), LossModel(0.1, 3), LossModel(0.1, 4)
    lost = [a.lost(*k) for k in keys]
    assert lost == [b.lost(*k) for k in keys]
    assert lost != [other.lost(*k) for k in keys]
    assert 0.08 < np.mean(lost) < 0.12  # 5000 draws: the binomial's sd is 0.004
    assert not any(LossModel(0.0, 3).lost(*k) for k in keys[:100])


def test_a_bus_loses_the_same_messages_under_any_key_prefix():
    """The loss is drawn on the key below the bus's prefix: a trial played as `ttbot trials` plays it
    (prefix `tt`) and as a campaign's chunk (`tt/<cell>/<chunk>`) loses the same messages, so a campaign
    cell gives the trials' outcomes whatever its chunks and workers."""
    session = open_session()
    try:
        loss = LossModel(0.1, 3)
        plain, chunk = Bus(session, "tt", loss=loss), Bus(session, "tt/c3/1", loss=loss)
        frames = [(trial, seq) for trial in range(3) for seq in range(300)]
        for name in ("frames", "observation", "command"):
            drawn = [plain.lost(plain.key(name), f) for f in frames]
            assert drawn == [chunk.lost(chunk.key(name), f) for f in frames], name
            assert 0.05 < np.mean(drawn) < 0.15, name
        assert not Bus(session, "tt").lost("tt/camera/frames", (0, 1))  # no loss model: nothing lost
    finally:
        session.close()


def test_trials_with_message_loss_end_every_trial_the_same_way_twice():
    """Lost frames, observations, predictions, arm states and commands neither stall the lockstep nor
    break its determinism; each key's losses are counted apart from transport losses (none)."""
    config = TrialsConfig(n=3, seed=4, camera_mode="projected", faults=Faults(loss=0.1))
    runs = [run_trials(config, progress=False) for _ in range(2)]
    sig = [[(r.outcome, r.commands, r.frames, r.faults) for r in run.records] for run in runs]
    assert sig[0] == sig[1]
    summary = runs[0].summary
    assert sum(summary["outcomes"].values()) == 3 and summary["messages"]["lost"] == 0
    per_key = summary["messages"]["per_key"]
    for name in ("camera/frames", "ball/observation", "ball/prediction", "arm/state"):
        assert per_key[f"tt/{name}"]["lost_by_fault"] > 0, name
    assert per_key["tt/ack/planner"]["lost_by_fault"] == 0  # the lockstep hand-overs are never lost
    injected = summary["faults"]["injected"]
    assert injected["frames_lost"] == per_key["tt/camera/frames"]["lost_by_fault"]


@pytest.mark.parametrize("node", ["predictor", "planner"])
def test_a_node_restarted_in_every_trial_loses_its_state_but_no_trial(node):
    """`restart=NODE` stops the node (its session closed) once per trial and starts a new one in its
    place: every trial completes, each counts its restart, and the message accounting still balances
    (the new node counts on where the old one stopped)."""
    config = TrialsConfig(n=2, seed=4, camera_mode="projected", faults=Faults.parse([f"restart={node}"]))
    run = run_trials(config, progress=False)
    assert len(run.records) == 2 and all(r.faults["restarts"] == 1 for r in run.records)
    assert run.summary["messages"]["lost"] == 0 and run.summary["faults"]["restart"] == node
    with pytest.raises(ConfigError, match="restart"):
        TrialsConfig(processes=True, faults=Faults(restart=node))
