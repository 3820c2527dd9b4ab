"""`StrokePlanner`: one hit candidate and the arm's start state in, the checked swing that returns the
ball out (step 3 of `planning.planner`, for each candidate until one succeeds).

`StrokePlanner.plan(candidate, prediction, target, start, ...)`:

a. a first test (when the arm is at rest): the fastest motion to the region cell's seed must fit
   the time to the hit;
b. the racket state that lands the ball on the target (`planning.racket.aim`, warm-started from
   the last solve, with the ball's spin there from `spin_at`), and the racket pose for its normal
   (`RacketIK.solve_pose`, seeded by the previous hit, the arm's configuration mid-swing, then the
   region cell's refined seed and its sampled configuration); from rest, the fastest motion to that
   pose must fit the time to the hit;
c. the hit joint velocity (`RacketIK.solve_velocity`),
d. the Ruckig swing to the hit state at the hit time, follow-through and return
   (`planning.motion.swing`; a hit too soon for the fastest swing fails here; one a little too
   soon is tried again still accelerating at contact, then with a higher, slower return),
e. the trajectory, sampled, checked by the drivers' own safety layer (`robots.safety.SafetyLayer`,
   with `safety_margin_m` more around the arm; the IK and the layer share one
   `robots.kinematics.ArmKinematics`): a violation fails the candidate.

It returns a frozen `Stroke` or raises the failure of the stage that stopped it (both in
`planning.result`), typed so that the retries choose by type: `NotInTime` (a or b's quick test),
`AimFailed` and `IKFailed` (b), `HitVelocityUnreachable` (c), `planning.motion.TooSlow` (d),
`SafetyRejected` (e).
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from planning.config import HitPlannerConfig
from planning.hit_point import CONTACT_OFFSET_M, HitCandidate
from planning.ik import PoseSolution, RacketIK, VelocitySolution
from planning.motion import Swing, TooSlow, fastest_s, hit_acceleration, swing
from planning.racket import RacketModel, RacketState, aim
from planning.result import (
    AimFailed,
    HitVelocityUnreachable,
    IKFailed,
    NotInTime,
    SafetyRejected,
    Stopwatch,
    Stroke,
)
from prediction.physics import DEFAULT, PhysicsConfig
from prediction.single import bounce_one
from prediction.table import NET_HEIGHT_M
from prediction.types import BallPrediction
from robots.kinematics import ArmKinematics
from robots.safety import SafetyLayer
from robots.spec import RobotSpec
from ttbot.errors import PlanningError, SafetyViolation

FloatArray = NDArray[np.float64]


def spin_at(prediction: BallPrediction, t: float, cfg: PhysicsConfig = DEFAULT) -> FloatArray:
    """The ball's spin [rad/s] at `t` [s]: the estimate's, decayed (exp(-k_w dt)), and changed by the
    predicted table bounce (`prediction.physics.bounce`, from the velocity sampled just before it)."""
    s = prediction.state
    w = np.array(s.spin, dtype=np.float64)
    bt = prediction.bounce_t
    if math.isfinite(bt) and s.t < bt <= t:
        w = w * math.exp(-cfg.k_spin_decay * (bt - s.t))
        before = np.flatnonzero(prediction.times < bt)
        v = prediction.sample_vel[before[-1]] if before.size else s.vel
        w2 = np.array(bounce_one([*np.asarray(v).tolist(), *w.tolist()], cfg)[3:])
        return w2 * math.exp(-cfg.k_spin_decay * (t - bt))
    return w * math.exp(-cfg.k_spin_decay * max(t - s.t, 0.0))


class _Task(NamedTuple):
    """One candidate's attempt: the candidate, the ball's spin at contact [rad/s], the target (x, y)
    [m], the start state, whether the arm starts at rest, and the IK seeds (the pose found goes first)."""

    cand: HitCandidate
    w_in: FloatArray
    target: FloatArray
    start: StartState
    at_rest: bool
    seeds: list[FloatArray]


class _Found(NamedTuple):
    """What one return model gave: racket state, pose, hit velocity, swing, acceleration share at contact."""

    racket: RacketState
    pose: PoseSolution
    velocity: VelocitySolution
    swing: Swing
    accel: float


class StartState(NamedTuple):
    """The commanded state a new plan starts from: time [s], q [rad], dq [rad/s], ddq [rad/s^2]."""

    t: float
    q: FloatArray
    dq: FloatArray
    ddq: FloatArray


class StrokePlanner:
    """Plans the swing for one hit candidate (see the module docstring).

    Attributes:
        spec, config: the robot and the planner's settings.
        kinematics: the arm's kinematics the IK and the safety check share.
        ik: the racket IK. safety: the safety layer every plan must pass (`safety_margin_m`).
    """

    def __init__(self, spec: RobotSpec, config: HitPlannerConfig) -> None:
        self.spec, self.config = spec, config
        c = config
        self.kinematics = ArmKinematics(spec)
        self.ik = RacketIK(spec, c.ik, c.safety.keep_out, self.kinematics)
        self.safety = SafetyLayer(spec, c.safety, margin_m=c.safety_margin_m, kinematics=self.kinematics)
        # per net margin, the boundary solve's last virtual aim less the nominal one (drag's
        # correction) and its Broyden Jacobian: the next solve's warm start
        self._aim_warm: dict[float, tuple[FloatArray, FloatArray]] = {}
        self._last_q_hit: tuple[FloatArray, FloatArray] | None = None  # (racket pos, q_hit)
        # what a candidate is tried with: the swing's acceleration at contact as configured, then the
        # faster one; the return as configured, then the higher, slower one
        self._accels = [c.hit_acceleration_fraction]
        fast = c.fast_hit_acceleration_fraction
        if fast is not None and fast > c.hit_acceleration_fraction:
            self._accels.append(fast)
        self._models = [c.racket]
        if c.slow_net_margin_m is not None and c.slow_net_margin_m > c.racket.net_margin_m:
            self._models.append(dataclasses.replace(c.racket, net_margin_m=c.slow_net_margin_m))

    def reset(self) -> None:
        """Forget the previous hit (its configuration seeds the next IK)."""
        self._last_q_hit = None

    def plan(
        self, cand: HitCandidate, prediction: BallPrediction, target: FloatArray, start: StartState,
        watch: Stopwatch,
    ) -> Stroke:  # fmt: skip
        """The stroke for `cand` (the module docstring), each stage's time added to `watch`; a
        `TTBotError` (a typed `PlanningError` of the stage that failed, or Ruckig's or the IK's) says
        why there is none."""
        cfg = self.config
        at_rest = bool(np.all(np.abs(start.dq) <= 0.05 * self.spec.dq_max))
        self._precheck(cand, start, at_rest, watch)
        w_in = spin_at(prediction, cand.t, cfg.physics)
        task = _Task(cand, w_in, target, start, at_rest, self._seeds(cand, start, at_rest))
        # the swing as configured; when it is a little too slow, again still accelerating at contact by
        # more of the limit (`_swing`); when still too slow, or the racket too fast, a higher, slower
        # return (less racket speed, so less joint speed to reach), if configured
        accels, models = self._accels, self._models
        for k, model in enumerate(models):
            tries = accels if k == 0 else accels[-1:]  # a raised return at the fastest swing
            try:
                found = self._stroke(task, model, tries, watch)
                break
            except (TooSlow, HitVelocityUnreachable) as exc:
                near = isinstance(exc, TooSlow) and exc.fastest_s <= 1.25 * exc.available_s
                if k + 1 == len(models) or not (near or isinstance(exc, HitVelocityUnreachable)):
                    raise
        note = ""
        if k > 0:
            note = f"t={cand.t:.3f}: the return was raised to {model.net_margin_m:.2f} m over the net"
        elif found.accel != accels[0]:
            note = f"t={cand.t:.3f}: the swing still accelerates at contact ({found.accel:.2f} of the limit)"
        with watch("motion"):
            traj = found.swing.trajectory(self.spec.joint_names, cfg.sample_dt_s)
        with watch("check"):
            try:
                self.safety.check(traj)
            except SafetyViolation as exc:
                raise SafetyRejected(f"safety layer: {exc.reason}") from exc
        return Stroke(
            candidate=cand,
            spin_in=w_in,
            racket=found.racket,
            pose=found.pose,
            velocity=found.velocity,
            t_start=start.t,
            hit_t=start.t + found.swing.hit_s,
            trajectory=traj,
            note=note,
        )

    def _precheck(self, cand: HitCandidate, start: StartState, at_rest: bool, watch: Stopwatch) -> None:
        """A cheap first test (20 us of Ruckig): from rest, the fastest motion to rest at the region
        cell's seed must fit the time to the hit (`precheck_factor` allows for a swing that arrives
        moving, which may be quicker). Skipped mid-swing (stopping is what takes time then) and when
        the candidate's own travel estimate leaves a clear margin; `_stroke` tests the hit pose too."""
        cfg = self.config
        with watch("precheck"):
            sure = cand.slack_s > 0.1 * (cand.t - start.t)
            fastest = (
                fastest_s(self.spec, start.q, start.dq, start.ddq, cand.seed, cfg.limit_fraction)
                if at_rest and not sure
                else 0.0
            )
        if fastest > cfg.precheck_factor * (cand.t - start.t):
            raise NotInTime(
                f"too slow: reaching even the region's seed takes {fastest:.3f} s, the hit is in "
                f"{cand.t - start.t:.3f} s"
            )

    def _seeds(self, cand: HitCandidate, start: StartState, at_rest: bool) -> list[FloatArray]:
        """IK seeds: mid-swing the arm's commanded configuration (already near a hit pose), then the
        region cell's (the racket already there, facing the opponent) and the cell's sampled
        configuration (another posture); from rest the cell's two alone (from the ready pose the IK
        next to never converges); first of all the previous hit's, for a hit point close to it."""
        seeds = [] if at_rest else [start.q]
        seeds += [cand.seed] if cand.alt_seed is None else [cand.seed, cand.alt_seed]
        last = self._last_q_hit
        if last is not None and np.linalg.norm(last[0] - cand.ball_pos) < self.config.reuse_hit_within_m:
            seeds.insert(0, last[1])
        return seeds

    def _stroke(self, task: _Task, model: RacketModel, accels: list[float], watch: Stopwatch) -> _Found:
        """Racket state, pose, hit velocity and swing for one candidate and one return model: the aim
        and the pose (`_aim_and_pose`), from rest the quick test that the pose can be reached in time,
        the hit velocity, and the swing (`_swing`)."""
        cfg, cand, start = self.config, task.cand, task.start
        rs, racket_pos, pose = self._aim_and_pose(task, model, watch)
        with watch("precheck"):
            fastest = (
                fastest_s(self.spec, start.q, start.dq, start.ddq, pose.q, cfg.limit_fraction)
                if task.at_rest
                else 0.0
            )
        if fastest > cfg.precheck_factor * (cand.t - start.t):
            raise NotInTime(
                f"too slow: reaching the hit pose at rest takes {fastest:.3f} s, the hit is in "
                f"{cand.t - start.t:.3f} s"
            )
        with watch("velocity"):
            vel = self.ik.solve_velocity(
                pose.q, rs.velocity, (pose.q - start.q) / max(cand.t - start.t, 1e-3)
            )
        if not vel.ok:
            raise HitVelocityUnreachable(
                f"hit velocity: racket speed {np.linalg.norm(rs.velocity):.2f} m/s not reachable within "
                f"the speed limits (error {vel.velocity_error_mps:.3f} m/s)"
            )
        sw, accel = self._swing(cand, start, pose.q, vel.dq, accels, watch)
        self._aim_warm[model.net_margin_m] = (rs.virtual_aim - self._nominal(task.target, model), rs.jacobian)
        self._last_q_hit = (racket_pos.copy(), pose.q.copy())
        return _Found(rs, pose, vel, sw, accel)

    def _aim_and_pose(
        self, task: _Task, model: RacketModel, watch: Stopwatch
    ) -> tuple[RacketState, FloatArray, PoseSolution]:
        """The racket state for the return (warm-started from the last solve), the racket centre [m]
        and the pose (from each of the task's seeds until one reaches it; the pose found is put first
        among them, for a next try with another model)."""
        cfg, cand = self.config, task.cand
        guess, jac = self._aim_start(task.target, model)
        with watch("aim"):
            try:
                rs = aim(cand.ball_pos, cand.ball_vel, task.w_in, task.target, model, cfg.physics, guess, jac)
            except PlanningError as exc:
                raise AimFailed(str(exc)) from exc
        with watch("ik"):
            racket_pos = cand.ball_pos - CONTACT_OFFSET_M * rs.normal
            for seed in task.seeds:
                pose = self.ik.solve_pose(racket_pos, rs.normal, seed)
                if pose.reached:
                    break
        if not pose.reached:
            raise IKFailed(
                f"IK: racket pose not reached (error {pose.position_error_m:.3f} m, "
                f"{pose.normal_error_rad:.3f} rad)"
            )
        task.seeds.insert(0, pose.q)
        return rs, racket_pos, pose

    def _swing(
        self, cand: HitCandidate, start: StartState, q_hit: FloatArray, dq_hit: FloatArray,
        accels: list[float], watch: Stopwatch,
    ) -> tuple[Swing, float]:  # fmt: skip
        """The Ruckig swing to the hit state at the candidate's time with the first of `accels` (shares
        of the acceleration limit at contact) with which it is in time, and that share; a swing a
        little too slow (within 25 %) is tried with the next."""
        cfg, t0 = self.config, start.t
        with watch("motion"):
            for j, accel in enumerate(accels):
                ddq_hit = hit_acceleration(self.spec, dq_hit, accel, cfg.limit_fraction)
                try:
                    sw = swing(
                        self.spec, t0, start.q, start.dq, start.ddq, q_hit, dq_hit, cand.t - t0,
                        limit_fraction=cfg.limit_fraction, ddq_hit=ddq_hit,
                    )  # fmt: skip
                    break
                except TooSlow as exc:
                    if j + 1 == len(accels) or exc.fastest_s > 1.25 * exc.available_s:
                        raise
        return sw, accel

    def _nominal(self, target: FloatArray, model: RacketModel) -> FloatArray:
        """The drag-free aim: the target (x, y) and the wanted ball-centre height over the net [m]."""
        return np.array(
            [target[0], target[1], NET_HEIGHT_M + model.net_margin_m + self.config.physics.ball_radius_m]
        )

    def _aim_start(self, target: FloatArray, model: RacketModel) -> tuple[FloatArray, FloatArray | None]:
        """Warm start (virtual aim, Broyden Jacobian) of the boundary solve for `model`."""
        nominal = self._nominal(target, model)
        warm = self._aim_warm.get(model.net_margin_m)
        return (nominal, None) if warm is None else (nominal + warm[0], warm[1])
