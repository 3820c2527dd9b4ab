"""Planner node: `BallPrediction`s and `JointState`s in, `JointTrajectory` commands out.

The node is the transport of `planning.session.HitSession`: it takes each frame's prediction and arm
state off the bus, hands them to the session, and publishes the plan's summary and the command the
session returns. Every new prediction may re-plan. A plan takes effect `latency_s` after the
frame that caused it (the latency model); the `HitPlanner` starts it from the
state its running plan commands at that instant (continuous in position,
velocity and acceleration), or from the measured state before the first plan.
"""

from __future__ import annotations

import math

import robots
from planning.config import HitPlannerConfig
from planning.session import HitSession
from prediction.types import BallPrediction
from robots.trajectory import JointState
from ttbot.messages import Ack, PlanSummary, TrialInfo
from ttbot.nodes.base import LockstepNode
from ttbot.nodes.config import NodeConfig
from ttbot.transport import Bus, Latest, Queue

NAN3 = (math.nan, math.nan, math.nan)


def _vec3(values: list[float]) -> tuple[float, float, float]:
    return (float(values[0]), float(values[1]), float(values[2])) if len(values) == 3 else NAN3


class PlannerNode(LockstepNode):
    """Runs the `HitSession` on each prediction and sends the swing to the arm."""

    name = "planner"

    def __init__(self, bus: Bus, config: NodeConfig) -> None:
        super().__init__(bus, config)
        self.session = HitSession(
            robots.load(config.robot), HitPlannerConfig(latency_s=config.latency_s), target=config.target
        )
        self.acks: Queue[Ack] | None = None
        self.latest_predictions: Latest[BallPrediction] | None = None
        self.latest_states: Latest[JointState] | None = None
        if config.free:  # real time: only the newest prediction and arm state matter
            self.latest_predictions = bus.latest("prediction", BallPrediction)
            self.latest_states = bus.latest("state", JointState)
        else:
            self.acks = bus.queue("ack/predictor", Ack)
            self.predictions: Queue[BallPrediction] = bus.queue("prediction", BallPrediction)
            self.states: Queue[JointState] = bus.queue("state", JointState)
        self.trials: Queue[TrialInfo] | None = None if config.free else bus.queue("trial", TrialInfo)
        self.cmd_pub = bus.publisher("command")
        self.plan_pub = bus.publisher("plan")
        self.state: JointState | None = None

    def upstream(self) -> Queue[Ack] | Latest[BallPrediction]:
        if self.acks is not None:
            return self.acks
        assert self.latest_predictions is not None
        return self.latest_predictions

    def new_trial(self, trial: int) -> None:
        # a fresh planner (`HitSession.new_ball`): a trial plays the same whichever trials ran before
        # it in this process
        self.state = None
        if self.trials is None:  # free-running: the newest TrialInfo, if the simulator sends them
            self.session.new_ball(self.trial_info.target if self.trial_info is not None else None)
            return
        while True:
            info = self.wait(self.trials, f"trial info of trial {trial}")
            if info.trial == trial:
                self.session.new_ball(info.target)
                return

    def step(self, up: Ack | BallPrediction) -> bool:
        """Plan for this frame's prediction (lockstep: `up` is the predictor's Ack) or for `up` itself
        (free-running: the newest prediction, with the newest arm state)."""
        if isinstance(up, BallPrediction):
            assert self.latest_states is not None
            self.state = self.latest_states.latest() or self.state
            if self.state is None:
                return False  # no arm on the bus yet
            state, pred = self.state, up
        else:
            # the simulator publishes one arm state per frame, before the frame: take exactly that one,
            # so that the plan does not depend on which message happened to arrive first
            now = self.take(self.states, lambda s: abs(s.t - up.t) <= 1e-9, f"arm state of frame {up.seq}")
            self.state = now or self.state  # one lost (the `loss` fault): the arm's previous state
            if not up.has_data or self.state is None:
                return False
            got = self.take(self.predictions, lambda p: p.seq == up.seq, f"prediction of frame {up.seq}")
            if got is None:  # lost on the way: nothing new to plan on
                return False
            state, pred = self.state, got
        command = self.session.step(pred, state)
        assert self.session.last is not None
        d = self.session.last.diagnostics
        self.plan_pub.put(
            PlanSummary(
                t=up.t,
                seq=up.seq,
                trial=self.trial,
                status=d.reason[:200],
                hit_t=d.hit_t,
                hit_pos=_vec3(d.ball_pos),
                racket_vel=_vec3(d.racket_vel),
                plan_ms=self.session.plan_ms,
            )
        )
        if command is None:
            return False
        self.cmd_pub.put(command)
        return True
