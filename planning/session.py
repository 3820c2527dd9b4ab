"""`HitSession`: the "observe, predict, plan, re-plan" loop of one ball after another, as the arm plays it.

For each ball `new_ball(target)`; then, for each new prediction with the arm's state at its frame,
`step(prediction, state)`: the `HitPlanner` plans, re-plans, keeps or commits the running stroke (and
knows when the ball has bounced), and `step` returns the command to send, a trajectory the arm is not
executing yet, or None (go on with the running one, if any). The planner node
(`ttbot.nodes.planner_node`) feeds it from the bus; `ttbot bench plan` (`ttbot.commands.planning`)
from the predictor on a simulated flight, with `commanded_state` as the arm.
"""

from __future__ import annotations

import math
import time

import numpy as np
from numpy.typing import ArrayLike

from planning.config import HitPlannerConfig
from planning.planner import HitPlanner
from planning.region import HittingRegion
from planning.result import PlanResult
from prediction.types import BallPrediction
from robots.spec import RobotSpec
from robots.trajectory import JointState, JointTrajectory


class HitSession:
    """Predictions and arm states in, the commands to send out, one ball after another (the module
    docstring).

    Attributes:
        planner: the `HitPlanner` of the ball in play.
        target: the landing target (x, y) [m] of the ball in play.
        running: the last plan with a trajectory, the one the arm executes (None before one).
        last: the last plan, with or without a trajectory (None before one).
        plan_ms, plan_cpu_ms: wall and process CPU time of the last plan [ms].
    """

    def __init__(
        self,
        spec: RobotSpec,
        config: HitPlannerConfig | None = None,
        *,
        region: HittingRegion | None = None,
        target: ArrayLike = (0.9, 0.0),
    ) -> None:
        self.spec = spec
        self.planner = HitPlanner(spec, config, region=region)
        self.target = target
        self.running: PlanResult | None = None
        self.last: PlanResult | None = None
        self.plan_ms = self.plan_cpu_ms = math.nan

    def new_ball(self, target: ArrayLike | None = None) -> None:
        """Start the next ball (to `target`, or to the last one's target when None): nothing of the
        last ball's plans, hit pose or bounce carries over. The planner is made anew (same config and
        region), so that no solver warm start carries over either and a ball plays the same whichever
        balls came before it."""
        p = self.planner
        self.planner = HitPlanner(self.spec, p.config, region=p.region)
        self.running = self.last = None
        if target is not None:
            self.target = target

    def step(self, prediction: BallPrediction, state: JointState) -> JointTrajectory | None:
        """Plan for a new `prediction` from the arm's `state` (`HitPlanner.plan`; the plan is `last`,
        its time `plan_ms`): the trajectory to send in place of the running one, or None when there is
        nothing new to send (no feasible swing, or the running plan kept or committed).

        Raises:
            PlanningError: a malformed target, state or prediction (`HitPlanner.plan`).
        """
        tic, cpu = time.perf_counter(), time.process_time()
        result = self.planner.plan(prediction, state, self.target)
        self.plan_ms = 1e3 * (time.perf_counter() - tic)
        self.plan_cpu_ms = 1e3 * (time.process_time() - cpu)
        self.last = result
        if result.trajectory is None:
            return None
        new = self.running is None or result.trajectory is not self.running.trajectory
        self.running = result
        return result.trajectory if new else None

    def contact_passed(self, t: float) -> bool:
        """Whether the running plan's contact time is at or before `t` [s] (False before a plan)."""
        return self.running is not None and t >= self.running.diagnostics.hit_t

    def commanded_state(self, t: float) -> JointState:
        """The state at `t` [s] of an arm that follows the commands exactly: the running plan's commanded
        (q, dq, ddq), or the ready pose at rest before a plan (an open-loop run's arm)."""
        spec = self.spec
        if self.running is None or self.running.trajectory is None:
            q, dq, ddq = spec.q_ready, np.zeros(spec.nq), np.zeros(spec.nq)
        else:
            q, dq, ddq = self.running.trajectory.sample(t)
        return JointState(t=t, names=spec.joint_names, q=q, dq=dq, ddq=ddq)
