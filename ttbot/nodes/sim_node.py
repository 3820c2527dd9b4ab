"""The lockstep simulator node: the MuJoCo world is the clock master.

Per camera trigger it publishes the arm's `JointState` and the trigger's
`FrameSet`, waits (with a timeout) for the planner's `Ack` of that frame,
queues the command that came with it under the latency model, and steps the
physics to the next trigger. It also listens, as a bystander, to the
observations, predictions, commands and plan summaries, to measure what a
trial report needs (latencies, prediction error at the hit).

It watches the nodes' heartbeats too (`ttbot.nodes.liveness`): its waits poll in short slices, and a node
that died, failed or fell silent ends the trial at once with a `NodeFailure` that names it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from perception.observation import BallObservation
from prediction.types import BallPrediction
from robots.trajectory import JointTrajectory
from sim.ball import Ball
from sim.referee import EventKind, Outcome
from sim.trial import TrialWorld
from ttbot.errors import TransportError
from ttbot.messages import Ack, FrameSet, Heartbeat, PlanSummary, TrialInfo
from ttbot.nodes.liveness import WAIT_SLICE_S, Liveness
from ttbot.nodes.perception_node import encode_image
from ttbot.transport import Bus, Queue

SUBSCRIBED_S = 0.2  # after a node announces itself, how long its subscriptions take to reach us [s]
REALTIME_SETTLE_S = 0.2  # real time: the pause before and after a trial's frames [s] (wall time)
PREDICTION_LEAD_S = (
    0.10  # the prediction error "at hit" is that of the last prediction >= 100 ms before contact
)


@dataclass
class RealtimeCounts:
    """One real-time trial's costs of running at wall-clock pace.

    Attributes:
        frames_dropped: frames perception never processed (it takes the newest; it was busy) [-].
        predictions: predictions the predictor published [-].
        predictions_superseded: predictions the planner never planned on (a newer one came first) [-].
        late_plans: commands that reached the world after the instant they were to start [-].
        late_ms: how late each of those was [ms].
        world_lag_ms: at each camera trigger, how far the world's clock was behind the wall clock [ms].
        steps_behind: physics steps run more than one step behind the wall clock (catching up) [-].
        steps: physics steps of the trial [-].
        obs_to_prediction_ms, prediction_to_command_ms: for each command whose frame's observation and
            prediction both reached the world, the two legs of its observation-to-command latency
            (`TrialRecord.obs_to_command_ms`): the observation's arrival to its prediction's (the
            predictor's wait and update), and the prediction's to the command's (the planner's wait,
            plan and hand-over), wall time as the world's subscribers stamped them [ms].
        command_plan_ms: the planner's own wall time on each of those commands' frames (`PlanSummary.
            plan_ms`) [ms].
    """

    frames_dropped: int = 0
    predictions: int = 0
    predictions_superseded: int = 0
    late_plans: int = 0
    late_ms: list[float] = field(default_factory=list)
    world_lag_ms: list[float] = field(default_factory=list)
    steps_behind: int = 0
    steps: int = 0
    obs_to_prediction_ms: list[float] = field(default_factory=list)
    prediction_to_command_ms: list[float] = field(default_factory=list)
    command_plan_ms: list[float] = field(default_factory=list)


@dataclass
class TrialRecord:
    """Everything measured in one trial."""

    index: int
    ball: Ball
    target: tuple[float, float]
    outcome: Outcome = Outcome.MISSED  # until the trial is finished: as `_finish` counts an undecided one
    serve: bool = False  # the ball bounced first on the server's half (sim.referee)
    events: list[tuple[float, EventKind, tuple[float, float, float]]] = field(default_factory=list)
    hit_time: float | None = None
    landing: tuple[float, float] | None = None
    planned_hit: tuple[float, float, float] | None = None
    plan_status: str = ""
    commands: int = 0
    rejected: int = 0
    beyond_limits_steps: int = 0  # 1 ms steps with a joint outside its position limits (MuJoCo's state)
    frames: int = 0
    observations: int = 0
    prediction_error_at_hit_mm: float | None = None
    prediction_errors: list[tuple[float, float]] = field(
        default_factory=list
    )  # (time to hit [s], error [mm])
    plan_ms: list[float] = field(default_factory=list)
    obs_to_command_ms: list[float] = field(default_factory=list)
    realtime: RealtimeCounts | None = None  # what running at wall-clock pace cost (`--realtime` only)
    faults: dict[str, int] = field(default_factory=dict)  # what the faults injected (`sim.faults`)

    @property
    def landing_error_m(self) -> float | None:
        if self.landing is None:
            return None
        return float(math.hypot(self.landing[0] - self.target[0], self.landing[1] - self.target[1]))


class SimNode:
    """Runs trials in lockstep with the perception, predictor and planner nodes."""

    def __init__(self, bus: Bus, world: TrialWorld, timeout_s: float = 30.0, realtime: bool = False) -> None:
        self.bus, self.world, self.timeout_s, self.realtime = bus, world, timeout_s, realtime
        self.state_pub = bus.publisher("state")
        self.frames_pub = bus.publisher("frames")
        self.trial_pub = bus.publisher("trial")
        self.event_pub = bus.publisher("event")
        self.acks: Queue[Ack] = bus.queue("ack/planner", Ack)
        self.commands: Queue[JointTrajectory] = bus.queue("command", JointTrajectory)
        self.commands.stamp_arrivals()
        self.heartbeats: Queue[Heartbeat] = bus.queue("heartbeat", Heartbeat)
        self.obs_monitor: Queue[BallObservation] = bus.queue("observation", BallObservation)
        self.obs_monitor.stamp_arrivals()
        self.pred_monitor: Queue[BallPrediction] = bus.queue("prediction", BallPrediction)
        if realtime:
            self.pred_monitor.stamp_arrivals()
        self.pred_acks: Queue[Ack] = bus.queue("ack/predictor", Ack)
        self.plan_monitor: Queue[PlanSummary] = bus.queue("plan", PlanSummary)
        # real time: perception's acks count the frames it processed (lockstep: every frame)
        self.perception_acks: Queue[Ack] | None = bus.queue("ack/perception", Ack) if realtime else None
        if realtime:  # which plan each command came from (its frame), by arrival order
            self.plan_monitor.stamp_arrivals()
        self._pred_acks_expected = 0  # the predictor's acks the bystander queue has had, all trials
        self.liveness: Liveness | None = None  # watching the nodes, once they are ready
        self.restart_node: Callable[[str], None] | None = None  # the `restart` fault's (`NodeGroup.restart`)

    def wait_ready(self, nodes: tuple[str, ...], check: Callable[[], None] | None = None) -> None:
        """Wait until every named node has announced itself, then watch their heartbeats; `check()` (the
        owner's test that the nodes still run) is called between the slices of every wait, from now on."""
        waiting, end = set(nodes), time.monotonic() + self.timeout_s
        while waiting:
            hb = self.heartbeats.get(timeout=WAIT_SLICE_S)
            if hb is not None and hb.status == "ready":
                waiting.discard(hb.node)
            elif check is not None:
                check()
            if waiting and time.monotonic() > end:
                raise TransportError(f"nodes {sorted(waiting)} did not start within {self.timeout_s} s")
        time.sleep(SUBSCRIBED_S)
        self.liveness = Liveness(self.heartbeats, nodes, check)

    def _next(self, q: Queue[Ack], what: str) -> Ack:
        """The next message of `q`, waiting up to `timeout_s` in short slices; between them the nodes'
        liveness is checked, so that a dead node ends the wait within seconds, named, not after the timeout
        with the blame on the planner."""
        end = time.monotonic() + self.timeout_s
        while True:
            msg = q.get(timeout=WAIT_SLICE_S)
            if msg is not None:
                return msg
            if self.liveness is not None:
                self.liveness.check()
            if time.monotonic() > end:
                raise TransportError(f"lockstep: {what} did not come within {self.timeout_s} s")

    def _frameset(self, trial: int) -> tuple[FrameSet, float]:
        fd = self.world.trigger()
        cams = self.world.rig.names
        if fd.pixels is not None:
            pixels = tuple(fd.pixels.get(c) for c in cams)
            return FrameSet(
                t=fd.t, seq=fd.seq, trial=trial, cameras=cams, pixels=pixels, images=tuple(b"" for _ in cams)
            ), fd.t
        assert fd.images is not None
        images = tuple(b"" if (img := fd.images.get(c)) is None else encode_image(img) for c in cams)
        return FrameSet(
            t=fd.t, seq=fd.seq, trial=trial, cameras=cams, pixels=tuple(None for _ in cams), images=images
        ), fd.t

    def run_trial(
        self,
        trial: int,
        ball: Ball,
        seed: int,
        target: tuple[float, float],
        on_frame: Callable[[TrialWorld], None] | None = None,
    ) -> TrialRecord:
        """Play one ball to its end; `trial` numbers must differ from one trial to the next.
        `on_frame(world)` is called after each camera trigger's step (the video recorder uses it)."""
        w = self.world
        w.reset(ball, seed)
        rec = TrialRecord(index=trial, ball=ball, target=target)
        info = TrialInfo(t=w.t, trial=trial, target=target, seed=seed % 2**32)
        self.trial_pub.put(info)
        command_frame: list[tuple[int, float]] = []  # (frame seq, arrival wall time)
        seen_events = 0
        while not w.done:
            if w.t >= w.faults.restart_t and not w.faults.counts.restarts:
                self._restart(w.faults.faults.restart, info)
            self.bus.frame = (trial, w.seq + 1)  # the frame about to be triggered (message loss draws)
            self.state_pub.put(w.arm_state())
            fs, t_frame = self._frameset(trial)
            self.frames_pub.put(fs)
            traj = self._answer(fs, trial)
            if traj is not None:
                assert self.commands.arrivals is not None
                command_frame.append((fs.seq, self.commands.arrivals.get()))
                w.command(traj, t_frame)
                rec.commands += 1
            w.advance()
            rec.frames += 1
            if on_frame is not None:
                on_frame(w)
            for e in w.referee.events[seen_events:]:
                self.event_pub.put(e)
            seen_events = len(w.referee.events)
        self._settle(rec.frames - w.faults.counts.frames_lost)
        self._finish(rec, w, command_frame, self._lockstep_predictions(), self.plan_monitor.drain())
        return rec

    def _restart(self, name: str, info: TrialInfo) -> None:
        """The `restart` fault, between two frames: node `name` stopped and a new one started in its place
        (`restart_node`); once it has announced itself it is told the trial again (what a new node of a
        real system reads from a latched topic) and the trial goes on."""
        if self.restart_node is None:
            raise TransportError("the restart fault needs node threads to restart (`NodeGroup.restart`)")
        self.restart_node(name)
        assert self.liveness is not None  # the nodes are up: `wait_ready` has run
        self.liveness.await_restart(name, self.timeout_s)
        time.sleep(SUBSCRIBED_S)
        self.trial_pub.put(info)
        self.world.faults.counts.restarts += 1

    def _answer(self, fs: FrameSet, trial: int) -> JointTrajectory | None:
        """The lockstep hand-over of frame `fs`: the planner's answer to it and the command it sent, or
        None. Under the `loss` fault the simulator knows which of its own frame sets it lost (no node will
        answer those) and which commands the planner's bus lost (the draws are the same everywhere)."""
        counts = self.world.faults.counts
        if self.bus.lost(self.frames_pub.key):
            counts.frames_lost += 1
            return None
        ack = self._next(self.acks, f"the planner's answer to frame {fs.seq}")
        if (ack.seq, ack.trial) != (fs.seq, trial):
            raise TransportError(
                f"lockstep: planner answered frame {ack.seq} of trial {ack.trial}, "
                f"expected {fs.seq} of trial {trial}"
            )
        if not ack.has_data:
            return None
        if self.bus.lost(self.commands.key):
            counts.commands_lost += 1
            return None
        traj = self.commands.get(timeout=self.timeout_s)
        if traj is None:
            raise TransportError(f"lockstep: the command of frame {fs.seq} did not arrive")
        return traj

    def run_trial_realtime(
        self, trial: int, ball: Ball, seed: int, target: tuple[float, float]
    ) -> TrialRecord:
        """Play one ball at wall-clock pace (`ttbot trials --realtime`): the world steps 1 ms of physics per
        millisecond of wall time, sleeping when ahead and stepping on at once when behind (catching up,
        counted); it triggers the cameras at their rate, applies each command the moment it arrives
        (plus the arm's actuation latency) and never waits for a node. The nodes run free (`NodeConfig.
        free`): what their compute costs is real, and outcomes depend on the machine's timing."""
        w = self.world
        w.reset(ball, seed)
        rec = TrialRecord(index=trial, ball=ball, target=target, realtime=RealtimeCounts())
        rt = rec.realtime
        assert rt is not None and self.perception_acks is not None and self.commands.arrivals is not None
        self.trial_pub.put(TrialInfo(t=w.t, trial=trial, target=target, seed=seed % 2**32))
        time.sleep(REALTIME_SETTLE_S)  # the nodes take up the new trial before its first frame
        command_frame: list[tuple[int, float]] = []
        plans: list[tuple[float, PlanSummary]] = []  # (arrival, summary)
        preds: list[tuple[float, BallPrediction]] = []  # (arrival, prediction)
        seen_events, step_dt = 0, w.world.model.opt.timestep
        origin = time.perf_counter() - w.t  # wall time at sim time 0
        while not w.done:
            if rt.steps % w.steps_per_frame == 0:
                if self.liveness is not None:
                    self.liveness.check()
                self.bus.frame = (trial, w.seq + 1)
                self.state_pub.put(w.arm_state())
                fs, _ = self._frameset(trial)
                self.frames_pub.put(fs)
                rec.frames += 1
                rt.world_lag_ms.append(max(0.0, 1000.0 * (time.perf_counter() - origin - w.t)))
            arrived = self.commands.drain_stamped()
            plans += self.plan_monitor.drain_stamped()
            preds += self.pred_monitor.drain_stamped()
            self._apply_arrived(rec, arrived, plans, command_frame)
            w.step()
            rt.steps += 1
            for e in w.referee.events[seen_events:]:
                self.event_pub.put(e)
            seen_events = len(w.referee.events)
            ahead_s = w.t - (time.perf_counter() - origin)
            if ahead_s > 0:
                time.sleep(ahead_s)
            elif -ahead_s > step_dt:
                rt.steps_behind += 1
        time.sleep(REALTIME_SETTLE_S)  # the last messages of the trial arrive
        plans += self.plan_monitor.drain_stamped()
        preds += self.pred_monitor.drain_stamped()
        rt.frames_dropped = rec.frames - sum(1 for a in self.perception_acks.drain() if a.trial == trial)
        rt.predictions = len(preds)
        planned_on = sum(1 for a in self.acks.drain() if a.trial == trial)
        rt.predictions_superseded = max(0, len(preds) - planned_on)
        self.pred_acks.drain()
        obs_arrival = self._finish(rec, w, command_frame, [p for _, p in preds], [p for _, p in plans])
        self._latency_legs(rec, command_frame, obs_arrival, preds, plans)
        return rec

    def _latency_legs(
        self,
        rec: TrialRecord,
        command_frame: list[tuple[int, float]],
        obs_arrival: dict[int, float],
        preds: list[tuple[float, BallPrediction]],
        plans: list[tuple[float, PlanSummary]],
    ) -> None:
        """Real time: split each command's observation-to-command latency at its frame's prediction
        (`RealtimeCounts.obs_to_prediction_ms`, `prediction_to_command_ms`, `command_plan_ms`). Frame
        numbers restart with each trial, so a prediction counts only when it arrived after the
        observation of its frame in this trial, and a plan only when it is of this trial."""
        rt = rec.realtime
        assert rt is not None
        plan_ms = {p.seq: p.plan_ms for _, p in plans if p.trial == rec.index}
        for seq, arrival in command_frame:
            obs = obs_arrival.get(seq)
            if obs is None:
                continue
            pred = next((a for a, p in preds if p.seq == seq and a >= obs), None)
            if pred is None or pred > arrival:
                continue
            rt.obs_to_prediction_ms.append(1000.0 * (pred - obs))
            rt.prediction_to_command_ms.append(1000.0 * (arrival - pred))
            if seq in plan_ms:
                rt.command_plan_ms.append(plan_ms[seq])

    def _apply_arrived(
        self,
        rec: TrialRecord,
        arrived: list[tuple[float, JointTrajectory]],
        plans: list[tuple[float, PlanSummary]],
        command_frame: list[tuple[int, float]],
    ) -> None:
        """Real time: start each command that has `arrived` (arrival wall time, command) now, counting it
        late when its start has passed, and note the frame of the plan it came from (the newest of the
        trial's `plans` that arrived before it) in `command_frame`."""
        w, rt = self.world, rec.realtime
        assert rt is not None
        for arrival, traj in arrived:
            late_s = w.t - traj.t0
            if late_s > 0:
                rt.late_plans += 1
                rt.late_ms.append(1000.0 * late_s)
            cause = [p.seq for a, p in plans if a <= arrival and p.trial == rec.index]
            if cause:
                command_frame.append((cause[-1], arrival))
            w.command(traj, w.t)
            rec.commands += 1

    def _settle(self, frames: int) -> None:
        """Wait until the bystander subscriptions have every message of the trial."""
        end = time.monotonic() + self.timeout_s
        while self.pred_acks.counts.received < self._pred_acks_expected + frames:
            if time.monotonic() > end:
                raise TransportError("lockstep: the predictor's acks of the trial did not all arrive")
            time.sleep(0.001)
        self._pred_acks_expected += frames

    def _lockstep_predictions(self) -> list[BallPrediction]:
        """The trial's predictions: as many as the predictor's acks say it published."""
        key = self.pred_monitor.key  # predictions the predictor's bus lost (`loss`) never come
        n_has = sum(
            1 for a in self.pred_acks.drain() if a.has_data and not self.bus.lost(key, (a.trial, a.seq))
        )
        preds = [self.pred_monitor.get(timeout=self.timeout_s) for _ in range(n_has)]
        if any(p is None for p in preds):
            raise TransportError("lockstep: a prediction did not reach the simulator's monitor")
        return [p for p in preds if p is not None]

    def _finish(
        self,
        rec: TrialRecord,
        w: TrialWorld,
        command_frame: list[tuple[int, float]],
        preds: list[BallPrediction],
        plans: list[PlanSummary],
    ) -> dict[int, float]:
        """Fill `rec` from the trial's end: outcome, events, prediction errors, latencies, plans; return
        the wall time at which each frame's observation reached the world, by frame."""
        ref = w.referee
        rec.faults = w.faults.counts.as_dict() if w.faults.faults.any else {}
        rec.outcome = ref.outcome or Outcome.MISSED
        rec.serve = ref.serve
        rec.events = [(e.t, e.kind, e.pos) for e in ref.events]
        rec.hit_time = ref.hit_time
        rec.rejected, rec.beyond_limits_steps = len(w.rejected), w.beyond_limits_steps
        if rec.hit_time is not None:
            after = [e for e in ref.events if e.t > rec.hit_time and e.kind == EventKind.BOUNCE_OPPONENT]
            if after and rec.outcome == Outcome.RETURNED:
                rec.landing = (after[0].pos[0], after[0].pos[1])
        if rec.hit_time is not None and w.ball_at_hit is not None:
            best: tuple[float, float] | None = None
            for p in preds:
                assert p is not None
                lead = rec.hit_time - p.t
                if lead <= 0 or p.times.size < 2 or not p.times[0] <= rec.hit_time <= p.times[-1]:
                    continue
                guess = np.array([np.interp(rec.hit_time, p.times, p.samples[:, k]) for k in range(3)])
                err = 1000.0 * float(np.linalg.norm(guess - w.ball_at_hit))
                rec.prediction_errors.append((lead, err))
                if lead >= PREDICTION_LEAD_S and (best is None or lead < best[0]):
                    best = (lead, err)
            rec.prediction_error_at_hit_mm = best[1] if best else None
        obs_arrival: dict[int, float] = {}
        for arrival, obs in self.obs_monitor.drain_stamped():
            obs_arrival[obs.seq] = arrival
            rec.observations += 1
        rec.obs_to_command_ms = [
            1000.0 * (arr - obs_arrival[seq]) for seq, arr in command_frame if seq in obs_arrival
        ]
        plans = [p for p in plans if p.trial == rec.index]
        rec.plan_ms = [p.plan_ms for p in plans]
        if plans:
            rec.plan_status = plans[-1].status
            planned = [p for p in plans if not math.isnan(p.hit_t)]
            if planned:
                rec.planned_hit = planned[-1].hit_pos
        return obs_arrival
