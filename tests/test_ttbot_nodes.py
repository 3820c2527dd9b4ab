"""Nodes on a real Zenoh session. Free-running, the predictor predicts from every observation, the planner
plans from the newest prediction and arm state, and a command reaches the arm's key; a message a node cannot
handle is dropped and counted, and the node goes on. In lockstep, a node whose step fails says so in its
heartbeat, and the simulator's watch names it."""

from __future__ import annotations

import dataclasses
import threading
import time

import cv2
import numpy as np
import pytest

import robots
from perception.observation import BallObservation
from perception.rig import load_rig
from prediction.predictor import Predictor, PredictorConfig
from prediction.types import BallPrediction
from robots.trajectory import JointState, JointTrajectory
from sim.flight import fly
from sim.launcher import launch
from tests.predictions import physics_prediction
from ttbot.loss import LossModel
from ttbot.messages import Ack, FrameSet, Heartbeat
from ttbot.nodes.config import NodeConfig
from ttbot.nodes.group import make_node
from ttbot.nodes.liveness import Liveness, NodeFailure
from ttbot.transport import Bus, free_loopback_port, open_session


def test_free_running_predictor_and_planner_send_a_swing():
    """Observations of a MuJoCo flight, published in real time, make the free-running nodes send a swing
    that starts after the arm state it was planned from."""
    session = open_session()
    bus = Bus(session, prefix="freetest")
    config = NodeConfig(prefix="freetest", predictor="physics", free=True, timeout_s=5.0)
    stop = threading.Event()
    nodes = [make_node(name, bus, config) for name in ("predictor", "planner")]
    threads = [threading.Thread(target=n.run, args=(stop,), daemon=True) for n in nodes]
    preds = bus.queue("prediction", BallPrediction)
    commands = bus.queue("command", JointTrajectory)
    obs_pub, state_pub = bus.publisher("observation"), bus.publisher("state")
    spec = robots.load("kr6")
    try:
        for th in threads:
            th.start()
        time.sleep(0.3)
        ball = launch("amateur", 1, 3)[0]
        flight = fly(ball, sample_dt_s=0.005)
        rng = np.random.default_rng(0)
        for i, (t, p) in enumerate(zip(flight.times, flight.pos, strict=True)):
            if p[0] < -1.2:
                break
            state_pub.put(
                JointState(t=float(t), names=spec.joint_names, q=spec.q_ready, dq=np.zeros(spec.nq))
            )
            xyz = p + rng.normal(0, 0.002, 3)
            obs_pub.put(BallObservation(t=float(t), seq=i, xyz=xyz, cov=np.eye(3) * 4e-6, cameras=("l", "r")))
            time.sleep(0.002)
        end = time.monotonic() + 10
        while commands.counts.received == 0 and time.monotonic() < end:
            time.sleep(0.05)
        assert preds.counts.received > 20
        swing = commands.get(timeout=1.0)
        assert swing is not None, "the free-running planner sent no command"
        assert swing.names == spec.joint_names and swing.t0 >= 0.0
        assert all(n.errors == 0 for n in nodes)
    finally:
        stop.set()
        for th in threads:
            th.join(timeout=5)
        session.close()


class Served:
    """One node running in a thread on its own session, and a second session that talks to it."""

    def __init__(self, name: str, prefix: str, free: bool, loss: LossModel | None = None) -> None:
        port = free_loopback_port()
        self.session = open_session(listen=[f"tcp/127.0.0.1:{port}"])
        self.node_session = open_session(connect=[f"tcp/127.0.0.1:{port}"])
        self.bus = Bus(self.session, prefix=prefix)
        self.acks = self.bus.queue(f"ack/{name}", Ack)
        self.beats = self.bus.queue("heartbeat", Heartbeat)
        config = NodeConfig(prefix=prefix, predictor="physics", free=free, timeout_s=5.0)
        self.node = make_node(name, Bus(self.node_session, prefix=prefix, loss=loss), config)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.failure: BaseException | None = None
        self.thread.start()
        assert self.beat(lambda hb: hb.status == "ready") is not None, f"{name} did not start"
        time.sleep(0.3)  # its subscriptions reach this session's publishers

    def _run(self) -> None:
        try:
            self.node.run(self.stop)
        except Exception as exc:
            self.failure = exc

    def beat(self, want, timeout: float = 5.0) -> Heartbeat | None:
        """The first heartbeat of the node for which `want(hb)` holds, within `timeout` [s]."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            hb = self.beats.get(timeout=0.1)
            if hb is not None and hb.node == self.node.name and want(hb):
                return hb
        return None

    def halt(self) -> None:
        """Stop the node (its heartbeats stop with it)."""
        self.stop.set()
        self.thread.join(timeout=5)

    def close(self) -> None:
        self.halt()
        self.node_session.close()
        self.session.close()


@pytest.fixture
def rig():
    return load_rig()


def png_frames(rig, seq: int, corrupt: str = "") -> FrameSet:
    """A trigger's black PNG frames (no ball in them); camera `corrupt`'s is a truncated PNG."""
    images = []
    for cam in rig.cameras:
        ok, png = cv2.imencode(".png", np.zeros((cam.height, cam.width, 3), np.uint8))
        assert ok
        images.append(png.tobytes()[:40] if cam.name == corrupt else png.tobytes())
    return FrameSet(
        t=0.005 * seq, seq=seq, trial=0, cameras=rig.names, pixels=(None,) * len(images), images=tuple(images)
    )


def test_a_free_perception_node_drops_a_corrupt_png_and_answers_the_next_frame(rig):
    """A frame set with a corrupt PNG does not end a free-running perception node: the frame is dropped
    (no Ack), counted by kind in its heartbeat, and the next good frame is answered."""
    served = Served("perception", "survive/perception", free=True)
    frames = served.bus.publisher("frames")
    try:
        frames.put(png_frames(rig, 1, corrupt=rig.names[0]))
        hb = served.beat(lambda hb: "dropped" in hb.status)
        assert hb is not None and hb.status == "alive; dropped 1: DecodeError 1"
        frames.put(png_frames(rig, 2))
        ack = served.acks.get(timeout=5.0)
        assert ack is not None and ack.seq == 2 and not ack.has_data  # black frames: no ball, but answered
        assert served.thread.is_alive() and served.node.errors == 0
        assert served.node.dropped == {"DecodeError": 1}
    finally:
        served.close()


def test_a_free_planner_drops_a_one_sample_prediction_and_plans_the_next():
    """A decodable prediction with a single sample (the planner needs two) is dropped and counted as a
    PlanningError; the free-running planner goes on and answers the next, good, prediction."""
    served = Served("planner", "survive/planner", free=True)
    spec = robots.load("kr6")
    try:
        served.bus.publisher("state").put(
            JointState(t=0.0, names=spec.joint_names, q=spec.q_ready, dq=np.zeros(spec.nq))
        )
        time.sleep(0.1)
        good = physics_prediction(np.array([1.2, 0.0, 0.3]), np.array([-6.0, 0.0, 1.0]), t=0.01)
        one = dataclasses.replace(
            good, seq=1, times=good.times[:1], samples=good.samples[:1], sample_vel=good.sample_vel[:1]
        )
        predictions = served.bus.publisher("prediction")
        predictions.put(one)
        hb = served.beat(lambda hb: "dropped" in hb.status)
        assert hb is not None and hb.status == "alive; dropped 1: PlanningError 1"
        predictions.put(dataclasses.replace(good, seq=2))
        ack = served.acks.get(timeout=10.0)
        assert ack is not None and ack.seq == 2
        assert served.thread.is_alive() and served.node.errors == 0
    finally:
        served.close()


def test_a_lockstep_node_whose_step_fails_is_named_with_the_reason(rig):
    """In lockstep a failed step cannot be skipped (the next node waits for its answer): the node says
    why in a "failed" heartbeat and stops, and the simulator's watch raises a NodeFailure naming it at
    once, instead of timing out on the planner."""
    served = Served("perception", "survive/lockstep", free=False)
    liveness = Liveness(served.beats, ["perception"])
    try:
        served.bus.publisher("frames").put(png_frames(rig, 1, corrupt=rig.names[-1]))
        end = time.monotonic() + 5.0
        with pytest.raises(NodeFailure, match=r"perception: failed: frame 1 of trial 0: DecodeError"):
            while time.monotonic() < end:
                liveness.check()
                time.sleep(0.05)
        served.thread.join(timeout=5)
        assert served.node.errors == 1 and served.failure is not None
    finally:
        served.close()


def test_a_silent_node_is_declared_dead():
    """A node whose heartbeats stop (its process killed, say) is named once `dead_after_s` has passed
    without one, not before."""
    served = Served("predictor", "survive/silent", free=False)
    liveness = Liveness(served.beats, ["predictor"], dead_after_s=0.6)
    try:
        time.sleep(0.8)
        liveness.check()  # it beats: alive
        served.halt()  # it stops beating
        time.sleep(0.3)
        liveness.check()  # not yet
        with pytest.raises(NodeFailure, match=r"predictor: no heartbeat for 0\.[6-9] s"):
            end = time.monotonic() + 3.0
            while time.monotonic() < end:
                liveness.check()
                time.sleep(0.05)
    finally:
        served.close()


def test_under_message_loss_a_lockstep_node_waits_for_a_late_input_and_skips_a_lost_one_at_once():
    """Under the `loss` fault a lockstep node knows from the shared draws (`LossModel`) which of its inputs
    were lost: it answers those frames at once, without data, and waits for every other input however late
    it comes (here 80 ms after its frame's hand-over), so that a loaded machine plays the trials a quiet one
    does. Its predictions are those of a `Predictor` fed the same surviving observations."""
    loss = LossModel(0.3, seed=5)
    served = Served("predictor", "lossy/predictor", free=False, loss=loss)
    acks, observations = served.bus.publisher("ack/perception"), served.bus.publisher("observation")
    drawer = Bus(served.session, served.bus.prefix, loss=loss)
    reference = Predictor(PredictorConfig(mode="physics"))
    flight = fly(launch("amateur", 1, 3)[0], sample_dt_s=0.005)
    rng = np.random.default_rng(0)
    try:
        answered = []
        for seq, (t, p) in enumerate(zip(flight.times[:30], flight.pos[:30], strict=True), start=1):
            obs = BallObservation(
                t=float(t), seq=seq, xyz=p + rng.normal(0, 0.002, 3), cov=np.eye(3) * 4e-6, cameras=("l", "r")
            )
            lost = drawer.lost(observations.key, (0, seq))  # what the perception node's bus would draw
            acks.put(Ack(t=float(t), seq=seq, trial=0, node="perception", has_data=True))
            if not lost:
                time.sleep(0.08)
                observations.put(obs)
            ack = served.acks.get(timeout=5.0)
            assert ack is not None and ack.seq == seq
            expected = not lost and reference.update(obs.t, obs.seq, obs.xyz, obs.cov) is not None
            answered.append((lost, ack.has_data, expected))
        assert any(lost for lost, _, _ in answered) and not all(lost for lost, _, _ in answered)
        assert sum(has for _, has, _ in answered) > 10
        assert [has for _, has, _ in answered] == [exp for _, _, exp in answered]
        assert served.node.errors == 0 and served.failure is None
    finally:
        served.close()
