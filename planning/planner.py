"""`HitPlanner`: a ball prediction and the arm's state in, a joint trajectory that returns the ball out.

One `plan` call:

1. start state: the state at which the new plan takes effect (`state.t + latency_s`): the previous
   plan's commanded (q, dq, ddq) at that instant while one is running (so the command stays
   continuous in position, velocity and acceleration), else the measured state;
2. commit: within `commit_s` of the running plan's contact the plan is kept as it is;
3. hit candidates along the prediction after the bounce (`planning.hit_point`), best first (a
   re-plan tries the running plan's hit time first, `candidate_at`); for each, until one succeeds:
   a. a first test (when the arm is at rest): the fastest motion to the region cell's seed must fit
      the time to the hit;
   b. the racket state that lands the ball on the target (`planning.racket.aim`, warm-started from
      the last solve), and the racket pose for its normal (`RacketIK.solve_pose`, seeded by the
      previous hit, the arm's configuration mid-swing, then the region cell's refined seed and its
      sampled configuration); from rest, the fastest motion to that pose must fit the time to the
      hit;
   c. the hit joint velocity (`RacketIK.solve_velocity`),
   d. the Ruckig swing to the hit state at the hit time, follow-through and return
      (`planning.motion.swing`; a hit too soon for the fastest swing fails here; one a little too
      soon is tried again still accelerating at contact, then with a higher, slower return),
   e. the trajectory, sampled, checked by the drivers' own safety layer (`robots.safety.SafetyLayer`,
      with `safety_margin_m` more around the arm; the IK and the layer share one
      `robots.kinematics.ArmKinematics`): a violation fails the candidate;
4. a `PlanResult`: the trajectory (None when every candidate failed) and its diagnostics.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from planning.config import HitPlannerConfig
from planning.hit_point import CONTACT_OFFSET_M, HitCandidate, candidate_at, candidates
from planning.ik import RacketIK
from planning.motion import TooSlow, fastest_s, hit_acceleration, swing
from planning.racket import RacketModel, RacketState, aim
from planning.region import HittingRegion, hitting_region
from planning.result import PlanDiagnostics, PlanResult
from prediction.physics import DEFAULT, PhysicsConfig
from prediction.single import bounce_one
from prediction.table import NET_HEIGHT_M
from prediction.types import BallPrediction
from robots.kinematics import ArmKinematics
from robots.safety import SafetyLayer
from robots.spec import RobotSpec
from robots.trajectory import JointState
from ttbot.errors import PlanningError, SafetyViolation, TTBotError

__all__ = ["HitPlanner", "HitPlannerConfig", "PlanDiagnostics", "PlanResult", "spin_at"]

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


def _check_inputs(prediction: BallPrediction, state: JointState) -> None:
    """Raise `PlanningError` naming what is malformed or not finite in the planner's inputs."""
    k = prediction.times.shape[0] if prediction.times.ndim == 1 else -1
    if k < 2 or prediction.samples.shape != (k, 3) or prediction.sample_vel.shape != (k, 3):
        raise PlanningError(
            f"prediction: times {prediction.times.shape}, samples {prediction.samples.shape} and sample_vel "
            f"{prediction.sample_vel.shape} must be (K,), (K, 3), (K, 3) with K >= 2"
        )
    # an array holds a NaN or an infinity exactly when its sum is not finite (the values are far
    # from overflowing)
    for name in ("times", "samples", "sample_vel", "cov"):
        if not math.isfinite(float(np.sum(getattr(prediction, name)))):
            raise PlanningError(f"prediction.{name} is not finite")
    s = prediction.state
    if not math.isfinite(float(np.sum(s.pos)) + float(np.sum(s.vel)) + float(np.sum(s.spin))):
        raise PlanningError("prediction.state is not finite")
    if prediction.cov.shape != (9, 9):
        raise PlanningError(f"prediction.cov has shape {prediction.cov.shape}, expected (9, 9)")
    if not math.isfinite(float(np.sum(state.q)) + float(np.sum(state.dq)) + float(np.sum(state.ddq))):
        raise PlanningError("joint state is not finite")


class HitPlanner:
    """Plans the swing that returns a predicted ball to a target (see the module docstring)."""

    def __init__(
        self, spec: RobotSpec, config: HitPlannerConfig | None = None, region: HittingRegion | None = None
    ):
        self.spec = spec
        self.config = config or HitPlannerConfig()
        self.region = region or hitting_region(spec, self.config.region)
        c = self.config
        self.kinematics = ArmKinematics(spec)
        self.ik = RacketIK(spec, c.ik, c.safety.keep_out, self.kinematics)
        self.safety = SafetyLayer(spec, c.safety, margin_m=c.safety_margin_m, kinematics=self.kinematics)
        self.active: PlanResult | None = None
        # per net margin, the boundary solve's last virtual aim less the nominal one (drag's
        # correction) and its Broyden Jacobian: the next solve's warm start
        self._aim_warm: dict[float, tuple[FloatArray, FloatArray]] = {}
        self._last_q_hit: tuple[FloatArray, FloatArray] | None = None  # (racket pos, q_hit)
        self._robot_bounce_t: float | None = None  # the ball's bounce on the robot's half, once predicted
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
        """Forget the running plan (e.g. after the arm was stopped) and the ball's bounce."""
        self.active = None
        self._last_q_hit = None
        self._robot_bounce_t = None

    def bounced(self, prediction: BallPrediction) -> bool:
        """Whether the ball has bounced on the robot's half already: an earlier prediction put its
        bounce there and that time has passed (then a bounce this prediction shows is the second,
        which ends the hittable window). Forgotten when the ball flies toward the opponent or is
        back over the opponent's half (a new ball); call it with every prediction, in order."""
        s = prediction.state
        if s.vel[0] > 0:
            self._robot_bounce_t = None
            return False
        if s.pos[0] > 0:  # not over the robot's half yet: a new ball, whose bounce is ahead
            self._robot_bounce_t = None
        if self._robot_bounce_t is not None and prediction.t >= self._robot_bounce_t:
            return True
        bt = prediction.bounce_t
        if math.isfinite(bt) and bt > prediction.t and prediction.bounce_pos[0] < 0:
            self._robot_bounce_t = bt
        return False

    def start_state(self, state: JointState) -> tuple[float, FloatArray, FloatArray, FloatArray]:
        """When a new plan takes effect [s] and the commanded (q, dq, ddq) it must start from."""
        t = state.t + self.config.latency_s
        act = self.active
        if act is not None and act.trajectory is not None and act.trajectory.t0 <= t <= act.trajectory.t_end:
            q, dq, ddq = act.trajectory.sample(t)
            return t, q, dq, ddq
        return t, np.array(state.q), np.array(state.dq), np.array(state.ddq)

    def plan(self, prediction: BallPrediction, state: JointState, target_xy: object) -> PlanResult:
        """Plan a return of `prediction`'s ball to `target_xy` (x, y) [m] from the arm's `state`.

        Call it on every new prediction. The result's trajectory starts at `state.t + latency_s` from
        the commanded state there and holds the approach, follow-through and return to the ready
        pose; send it in place of the previous one. When it is None (no feasible swing; the reason
        and each candidate's failure are in the diagnostics), keep executing `self.active`, the
        running plan, if any. Within `commit_s` of contact the running plan comes back unchanged
        (reason "committed"); so does it when the new prediction agrees with it (reason "kept", see
        `keep_within_m`).

        Raises:
            PlanningError: a target that is not a finite (x, y), a state of other joints, or a
                malformed or non-finite prediction or state.
        """
        t_begin = time.perf_counter()
        target = np.asarray(target_xy, dtype=np.float64).reshape(-1)
        if target.shape != (2,) or not np.all(np.isfinite(target)):
            raise PlanningError(f"target must be a finite (x, y) [m], got {target_xy!r}")
        if state.names != self.spec.joint_names:
            raise PlanningError(f"state joints {state.names} are not the robot's {self.spec.joint_names}")
        _check_inputs(prediction, state)
        bounced = self.bounced(prediction)
        t0, q0, dq0, ddq0 = self.start_state(state)
        act = self.active
        # the running plan, while its contact is still ahead
        ahead = act if act is not None and act.ok and t0 < act.diagnostics.hit_t else None
        if ahead is not None and ahead.diagnostics.hit_t <= t0 + self.config.commit_s:
            return self._unchanged(ahead, "committed", t_begin)
        if (
            ahead is not None
            and self._still_valid(ahead, prediction)
            and not (bounced and ahead.diagnostics.hit_t >= prediction.bounce_t)  # past the second bounce
        ):
            return self._unchanged(ahead, "kept", t_begin)
        diag = PlanDiagnostics(t_start=t0)
        timings = dict.fromkeys(("candidates", "precheck", "aim", "ik", "velocity", "motion", "check"), 0.0)
        tic = time.perf_counter()
        cands, why = candidates(prediction, t0, q0, self.spec.dq_max, self.region, self.config.hit, bounced)
        # a re-plan: a plan is running (before its contact, or in its follow-through and return)
        replan = act is not None and act.trajectory is not None and t0 <= act.trajectory.t_end
        if ahead is not None:
            # a re-plan first tries to keep the running plan's hit time: the smallest change of swing
            keep = candidate_at(
                prediction,
                ahead.diagnostics.hit_t,
                t0,
                np.array(ahead.diagnostics.q_hit),
                self.region,
                self.config.hit,
                bounced,
            )
            if keep is not None:
                cands = [keep] + [c for c in cands if abs(c.t - keep.t) >= self.config.hit.spacing_s]
        if replan:
            # the running plan stays in force if no re-plan succeeds: a re-plan tries only a few
            cands = cands[: self.config.replan_candidates]
        timings["candidates"] += time.perf_counter() - tic
        result: PlanResult | None = None
        over_budget = False
        budget = self.config.time_budget_ms
        for cand in cands:
            if budget is not None and 1e3 * (time.perf_counter() - t_begin) > budget:
                over_budget = True
                break
            try:
                result = self._try(cand, prediction, target, t0, q0, dq0, ddq0, diag, timings)
                break
            except TTBotError as exc:
                diag.tried.append(f"t={cand.t:.3f}: {exc}")
        diag.timings_ms = {k: 1e3 * v for k, v in timings.items()}
        diag.timings_ms["total"] = 1e3 * (time.perf_counter() - t_begin)
        if result is None:
            diag.reason = why if not cands else f"no feasible swing for {len(diag.tried)} hit candidates"
            if over_budget:
                diag.reason += f" (stopped at the {budget} ms budget)"
            return PlanResult(None, diag)
        self.active = result
        return result

    def _try(
        self, cand: HitCandidate, prediction: BallPrediction, target: FloatArray, t0: float, q0: FloatArray,
        dq0: FloatArray, ddq0: FloatArray, diag: PlanDiagnostics, timings: dict[str, float],
    ) -> PlanResult:  # fmt: skip
        cfg = self.config
        tic = time.perf_counter()
        # a cheap first test (20 us of Ruckig): from rest, the fastest motion to rest at the region
        # cell's seed must fit the time to the hit (`precheck_factor` allows for a swing that arrives
        # moving, which may be quicker). Skipped mid-swing (stopping is what takes time then) and when
        # the candidate's own travel estimate leaves a clear margin; `_stroke` tests the hit pose too
        at_rest = bool(np.all(np.abs(dq0) <= 0.05 * self.spec.dq_max))
        sure = cand.slack_s > 0.1 * (cand.t - t0)
        fastest = (
            fastest_s(self.spec, q0, dq0, ddq0, cand.seed, cfg.limit_fraction)
            if at_rest and not sure
            else 0.0
        )
        timings["precheck"] += time.perf_counter() - tic
        if fastest > cfg.precheck_factor * (cand.t - t0):
            raise PlanningError(
                f"too slow: reaching even the region's seed takes {fastest:.3f} s, the hit is in "
                f"{cand.t - t0:.3f} s"
            )
        w_in = spin_at(prediction, cand.t, cfg.physics)
        # IK seeds: mid-swing the arm's commanded configuration (already near a hit pose), then the
        # region cell's (the racket already there, facing the opponent) and the cell's sampled
        # configuration (another posture); from rest the cell's two alone (from the ready pose the IK
        # next to never converges); first of all the previous hit's, for a hit point close to it
        seeds = [] if at_rest else [q0]
        seeds += [cand.seed] if cand.alt_seed is None else [cand.seed, cand.alt_seed]
        if (
            self._last_q_hit is not None
            and np.linalg.norm(self._last_q_hit[0] - cand.ball_pos) < cfg.reuse_hit_within_m
        ):
            seeds.insert(0, self._last_q_hit[1])

        # the swing as configured; when it is a little too slow, again still accelerating at contact by
        # more of the limit (`_stroke`); when still too slow, or the racket too fast, a higher, slower
        # return (less racket speed, so less joint speed to reach), if configured
        accels, models = self._accels, self._models
        for k, model in enumerate(models):
            tries = accels if k == 0 else accels[-1:]  # a raised return at the fastest swing
            try:
                rs, pose, vel, sw, accel = self._stroke(cand, w_in, target, t0, q0, dq0, ddq0, seeds, at_rest,
                                                        model, tries, timings)  # fmt: skip
                break
            except PlanningError as exc:
                near = isinstance(exc, TooSlow) and exc.fastest_s <= 1.25 * exc.available_s
                if k + 1 == len(models) or not (near or str(exc).startswith("hit velocity")):
                    raise
        if k > 0:
            diag.tried.append(
                f"t={cand.t:.3f}: the return was raised to {model.net_margin_m:.2f} m over the net"
            )
        elif accel != accels[0]:
            diag.tried.append(
                f"t={cand.t:.3f}: the swing still accelerates at contact ({accel:.2f} of the limit)"
            )
        tic = time.perf_counter()
        traj = sw.trajectory(self.spec.joint_names, cfg.sample_dt_s)
        timings["motion"] += time.perf_counter() - tic

        tic = time.perf_counter()
        try:
            self.safety.check(traj)
        except SafetyViolation as exc:
            raise PlanningError(f"safety layer: {exc.reason}") from exc
        timings["check"] += time.perf_counter() - tic

        diag.ok, diag.reason = True, "planned"
        diag.hit_t = t0 + sw.hit_s
        diag.ball_pos, diag.ball_vel, diag.ball_spin = (
            cand.ball_pos.tolist(),
            cand.ball_vel.tolist(),
            w_in.tolist(),
        )
        diag.racket_pos, diag.racket_normal, diag.racket_vel = (
            (cand.ball_pos - CONTACT_OFFSET_M * rs.normal).tolist(),
            rs.normal.tolist(),
            rs.velocity.tolist(),
        )
        diag.ball_vel_out, diag.landing, diag.net_clearance_m = (
            rs.ball_vel_out.tolist(),
            rs.landing.tolist(),
            rs.net_clearance_m,
        )
        diag.q_hit, diag.dq_hit = pose.q.tolist(), vel.dq.tolist()
        diag.score, diag.score_terms = cand.score, dict(cand.terms)
        diag.ik_iterations, diag.aim_iterations = pose.iterations, rs.iterations
        return PlanResult(traj, diag)

    @staticmethod
    def _unchanged(act: PlanResult, reason: str, t_begin: float) -> PlanResult:
        """The running plan again, its diagnostics' reason set to `reason` ("committed" or "kept")."""
        d = PlanDiagnostics(**{**act.diagnostics.as_dict(), "reason": reason, "tried": []})
        d.timings_ms = {"total": 1e3 * (time.perf_counter() - t_begin)}
        return PlanResult(act.trajectory, d)

    def _still_valid(self, act: PlanResult, prediction: BallPrediction) -> bool:
        """Whether the new prediction puts the ball, at the running plan's hit time, where that plan
        expects it: within `keep_within_m` [m] and `keep_within_mps` [m/s]. Then re-planning would
        change little, and the running plan is kept (reason "kept")."""
        cfg, d = self.config, act.diagnostics
        if cfg.keep_within_m <= 0 or prediction.times.size < 2:
            return False
        t = d.hit_t
        if not prediction.times[0] <= t <= prediction.times[-1]:
            return False
        pos = np.array([np.interp(t, prediction.times, prediction.samples[:, k]) for k in range(3)])
        vel = np.array([np.interp(t, prediction.times, prediction.sample_vel[:, k]) for k in range(3)])
        return bool(
            np.linalg.norm(pos - np.asarray(d.ball_pos)) <= cfg.keep_within_m
            and np.linalg.norm(vel - np.asarray(d.ball_vel)) <= cfg.keep_within_mps
        )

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

    def _stroke(
        self, cand: HitCandidate, w_in: FloatArray, target: FloatArray, t0: float, q0: FloatArray,
        dq0: FloatArray, ddq0: FloatArray, seeds: list[FloatArray], at_rest: bool, model: RacketModel,
        accels: list[float], timings: dict[str, float],
    ) -> tuple[RacketState, Any, Any, Any, float]:  # fmt: skip
        """Racket state, pose, hit velocity, swing and its hit acceleration fraction for one candidate
        and one return model.

        The aim (warm-started from the last solve), the pose (from each of `seeds` until one reaches
        it; the pose found is put first in `seeds`, for a next try with another model), from rest the
        quick test that the pose can be reached in time, the hit velocity, and the swing with the
        first of `accels` (shares of the acceleration limit at contact) with which it is in time; a
        swing a little too slow (within 25 %) is tried with the next."""
        cfg = self.config
        guess, jac = self._aim_start(target, model)
        tic = time.perf_counter()
        rs = aim(cand.ball_pos, cand.ball_vel, w_in, target, model, cfg.physics, guess, jac)
        timings["aim"] += time.perf_counter() - tic

        tic = time.perf_counter()
        racket_pos = cand.ball_pos - CONTACT_OFFSET_M * rs.normal
        for seed in seeds:
            pose = self.ik.solve_pose(racket_pos, rs.normal, seed)
            if pose.reached:
                break
        timings["ik"] += time.perf_counter() - tic
        if not pose.reached:
            raise PlanningError(
                f"IK: racket pose not reached (error {pose.position_error_m:.3f} m, "
                f"{pose.normal_error_rad:.3f} rad)"
            )
        seeds.insert(0, pose.q)

        tic = time.perf_counter()
        fastest = fastest_s(self.spec, q0, dq0, ddq0, pose.q, cfg.limit_fraction) if at_rest else 0.0
        timings["precheck"] += time.perf_counter() - tic
        if fastest > cfg.precheck_factor * (cand.t - t0):
            raise PlanningError(
                f"too slow: reaching the hit pose at rest takes {fastest:.3f} s, the hit is in "
                f"{cand.t - t0:.3f} s"
            )

        tic = time.perf_counter()
        vel = self.ik.solve_velocity(pose.q, rs.velocity, (pose.q - q0) / max(cand.t - t0, 1e-3))
        timings["velocity"] += time.perf_counter() - tic
        if not vel.ok:
            raise PlanningError(
                f"hit velocity: racket speed {np.linalg.norm(rs.velocity):.2f} m/s not reachable within "
                f"the speed limits (error {vel.velocity_error_mps:.3f} m/s)"
            )

        tic = time.perf_counter()
        try:
            for j, accel in enumerate(accels):
                ddq_hit = hit_acceleration(self.spec, vel.dq, accel, cfg.limit_fraction)
                try:
                    sw = swing(
                        self.spec, t0, q0, dq0, ddq0, pose.q, vel.dq, cand.t - t0,
                        limit_fraction=cfg.limit_fraction, ddq_hit=ddq_hit,
                    )  # fmt: skip
                    break
                except TooSlow as exc:
                    if j + 1 == len(accels) or exc.fastest_s > 1.25 * exc.available_s:
                        raise
        finally:
            timings["motion"] += time.perf_counter() - tic
        self._aim_warm[model.net_margin_m] = (rs.virtual_aim - self._nominal(target, model), rs.jacobian)
        self._last_q_hit = (racket_pos.copy(), pose.q.copy())
        return rs, pose, vel, sw, accel
