"""`ttbot` commands of the planning family: `ttbot bench plan`.

The benchmark: balls from `sim.launcher.launch(distribution, n, seed)` fly alone in the MuJoCo
world (`sim.flight.fly`); their positions, with Gaussian noise (`--obs-noise-m`, each ball its own
noise stream), are fed at the rig's trigger rate to the predictor (`prediction.predictor.Predictor`
in its "physics" mode: the filter's estimate and covariance rolled forward by the flight and bounce
model) while the ball is in view of both cameras of one of the rig's pairs (`--rig`, default the
trials' own, `ttbot.trials.TRIALS_RIG`: a pair over each half); its `BallPrediction`s are what the
planner sees. They go, with the state of an arm that
follows its commands exactly, to the closed loop's own `planning.session.HitSession` (the planner
node's), so plans are made where the closed loop makes them:

* the first plan, from the ready pose at rest, at the first prediction the predictor publishes (its
  `init_points`-th observation in view) plus the perception latency (`sim.trial.LatencyModel`,
  10 ms); `--lead-s` plans that long before the ball reaches the hitting plane (`--hit-plane-x`)
  instead. When it finds no swing, the planner tries again from the ready pose at each next
  prediction, as the loop does, until one is found or the ball is past;
* then a re-plan at every prediction from the running plan's commanded state, until contact.

Figures:

* `plan_ms_p50`, `plan_ms_p99`: wall time of each ball's first plan [ms], and the process CPU time
  of the same calls (`plan_cpu_ms_*`: the machine may be shared, CPU time leaves out the waits for
  other processes); `retry_ms_p50`, the plans from the ready pose after a first that found no swing;
  `replan_ms_*`, the re-plans, and `replans`, their outcomes; `stage_ms_mean`, the first plans' time
  by stage;
* `reachable_rate`: balls the hitting region says can be met, at the first prediction;
* `feasible_rate`: of those, the balls for which a plan from the ready pose was found
  (`feasible_later` of them not at the first prediction but at a later one); `failures` counts why
  the others failed (the last try's reason);
* the open-loop aim of the executed (last) plan: the true MuJoCo ball at the planned hit time meets
  the planned racket (normal, velocity) under the planner's impact model and flies under the physics
  model to the table; `aim_error_m_median` is the distance of that landing to the target,
  `contact_offset_m_median` the true ball's distance from the planned contact point, and
  `first_plan_*` the same for the first plan found;
* `lead_s_median`: from that first plan to its planned contact [s];
* `safety_layer_rejections`: plans `robots.safety.SafetyLayer.check` rejected (the first and the
  executed plan of each ball are checked again by the safety layer itself, timed as
  `safety_check_ms_p50`).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sim.stats import percentile as _pct


def register(sub: argparse._SubParsersAction, bench: argparse._SubParsersAction) -> None:
    """Add this family's commands to `sub` and its benchmarks to `bench`."""
    p = bench.add_parser("plan", help="hit planning: timing, reachability, feasibility, open-loop aim")
    p.add_argument("--n", type=int, default=100, help="balls (default 100)")
    p.add_argument("--seed", type=int, default=0, help="launcher seed (default 0)")
    p.add_argument("--robot", default="kr6", help="robot name (default kr6)")
    p.add_argument("--distribution", default="amateur", help="launcher distribution (default amateur)")
    p.add_argument("--target", default="0.9,0.0", help="landing target X,Y on the opponent's half [m]")
    p.add_argument(
        "--lead-s", type=float, default=None,
        help="plan this long before the hitting plane [s] (default: at the loop's first prediction)",
    )  # fmt: skip
    p.add_argument(
        "--rig", default=None,
        help="camera rig YAML whose view gives the observations (default: the trials' full_table rig)",
    )  # fmt: skip
    p.add_argument("--hit-plane-x", type=float, default=-1.6, help="the hitting plane's x [m] (default -1.6)")
    p.add_argument(
        "--obs-noise-m", type=float, default=0.003, help="observation noise std [m] (default 0.003)"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p.add_argument("--verbose", action="store_true", help="print why each failed plan failed")
    p.set_defaults(func=_bench_plan)


def _target(text: str) -> np.ndarray:
    from ttbot.errors import InputError

    try:
        xy = np.array([float(v) for v in text.split(",")])
    except ValueError as exc:
        raise InputError(f"--target must be X,Y in metres, got {text!r}") from exc
    if xy.shape != (2,) or not np.all(np.isfinite(xy)) or xy[0] <= 0:
        raise InputError(f"--target must be X,Y on the opponent's half (X > 0), got {text!r}")
    return xy


def _interp(times: np.ndarray, values: np.ndarray, t: float) -> np.ndarray:
    return np.array([np.interp(t, times, values[:, k]) for k in range(values.shape[1])])


def _visible_from(flight: Any, rig: Any, dt: float) -> tuple[float, float]:
    """First frame time [s] at which both cameras of one of the rig's pairs see the ball, and the last
    of the frames from there on that one of them does."""
    cams = {c.name: c for c in rig.cameras}
    t = np.arange(0.0, float(flight.times[-1]) + 1e-9, dt)
    pos = np.array([_interp(flight.times, flight.pos, float(s)) for s in t])
    seen = np.zeros(t.size, dtype=bool)
    for pair in rig.pairs:
        a, b = (cams[n] for n in pair)
        seen |= (
            a.in_view(a.project(pos)) & b.in_view(b.project(pos))
            & (a.to_camera(pos)[:, 2] > 0) & (b.to_camera(pos)[:, 2] > 0)
        )  # fmt: skip
    if not seen.any():
        return math.inf, math.inf
    first = int(np.argmax(seen))
    gone = np.flatnonzero(~seen[first:])
    last = first + int(gone[0]) - 1 if gone.size else seen.size - 1
    return float(t[first]), float(t[last])


class _Observer:
    """The predictor in its "physics" mode (`prediction.predictor.Predictor`) on one flight: noisy
    observations of `flight` every `dt` [s] while it is in view (`t_from` to `t_until` [s]);
    `predict(t)` feeds those up to `t` and returns the `BallPrediction` the predictor publishes then
    (None before a track, or when no new observation came)."""

    def __init__(
        self, flight: Any, noise: float, rng: np.random.Generator, t_from: float, t_until: float, dt: float
    ) -> None:
        from prediction.predictor import Predictor, PredictorConfig

        self.flight, self.noise, self.rng = flight, noise, rng
        self.t_until, self.dt = t_until, dt
        self.predictor = Predictor(PredictorConfig(mode="physics"))
        self.next_t = t_from

    def predict(self, t: float) -> Any:
        cov = np.eye(3) * self.noise**2
        fed = False
        while self.next_t <= min(t, self.t_until) + 1e-9:
            xyz = _interp(self.flight.times, self.flight.pos, self.next_t)
            self.predictor.observe(self.next_t, xyz + self.rng.normal(0.0, self.noise, 3), cov)
            self.next_t += self.dt
            fed = True
        return self.predictor.predict() if fed else None


def _aim(
    flight: Any, d: Any, target: np.ndarray, impact: Any, fly_until_table: Any, racket: Any
) -> tuple[float | None, float]:
    """Landing error [m] (None if the return never comes down) when the true ball at the planned hit
    time meets the planned racket (impact model, physics flight), and the ball's distance from the
    planned contact point [m]."""
    p_true = _interp(flight.times, flight.pos, d.hit_t)
    v_true = _interp(flight.times, flight.vel, d.hit_t)
    w_true = _interp(flight.times, flight.spin, d.hit_t)
    v_out, w_out = impact(v_true, w_true, np.array(d.racket_normal), np.array(d.racket_vel), racket)
    land = fly_until_table(p_true, v_out, w_out)
    err = float(np.linalg.norm(land.pos[0, :2] - target)) if math.isfinite(float(land.t[0])) else None
    return err, float(np.linalg.norm(p_true - np.array(d.ball_pos)))


@dataclass
class _Tally:
    """What the benchmark gathers over the balls (the module docstring's figures, before percentiles)."""

    leads: list[float] = field(default_factory=list)
    plan_ms: list[float] = field(default_factory=list)
    plan_cpu_ms: list[float] = field(default_factory=list)
    replan_ms: list[float] = field(default_factory=list)
    retry_ms: list[float] = field(default_factory=list)
    aim_err: list[float] = field(default_factory=list)
    offsets: list[float] = field(default_factory=list)
    first_err: list[float] = field(default_factory=list)
    first_off: list[float] = field(default_factory=list)
    reasons: dict[str, int] = field(default_factory=dict)
    replan_reasons: dict[str, int] = field(default_factory=dict)
    stages: dict[str, list[float]] = field(default_factory=dict)
    safety_ms: list[float] = field(default_factory=list)
    rejected: list[str] = field(default_factory=list)
    n_tried: list[int] = field(default_factory=list)
    n_reach: int = 0
    n_feasible: int = 0
    later: int = 0


class _PlanBench:
    """`ttbot bench plan` (the module docstring): the balls' flights, the plans where the closed loop
    makes them, and the figures."""

    def __init__(self, args: argparse.Namespace) -> None:
        import robots
        from perception.rig import load_rig
        from planning.session import HitSession
        from prediction.estimator import EstimatorConfig
        from robots.safety import SafetyLayer
        from sim.trial import LatencyModel

        self.args, self.target = args, _target(args.target)
        self.spec = robots.load(args.robot)
        tic = time.perf_counter()
        self.session = HitSession(self.spec, target=self.target)  # the loop's, a new planner per ball
        self.setup_s = time.perf_counter() - tic
        from ttbot.trials import TrialsConfig

        self.rig = load_rig(args.rig or TrialsConfig().rig_file())
        self.frame_dt, self.latency = 1.0 / self.rig.trigger_hz, LatencyModel().perception_s
        self.init_points = EstimatorConfig().init_points
        self.safety = SafetyLayer(self.spec, self.session.planner.config.safety)
        self.tally = _Tally()

    def ball(self, i: int, ball: Any) -> None:
        """Fly ball `i`, plan it as the loop would, and tally its figures."""
        from sim.flight import fly

        args, tally = self.args, self.tally
        flight = fly(ball, duration_s=1.6, sample_dt_s=0.002, stop_at="dead")
        tb = flight.first_bounce_t
        after = np.flatnonzero((flight.times > tb) & (flight.pos[:, 0] <= args.hit_plane_x))
        t_cross = float(flight.times[after[0]]) if len(after) else float(flight.times[-1])
        seen_from, seen_until = _visible_from(flight, self.rig, self.frame_dt)
        if not math.isfinite(seen_from):
            tally.reasons["never in view"] = tally.reasons.get("never in view", 0) + 1
            return
        t_first = seen_from + (self.init_points - 1) * self.frame_dt  # the predictor's first prediction
        if args.lead_s is not None:
            t_first = max(t_first, t_cross - args.lead_s)
        # each ball its own noise stream: a change to one ball's plans leaves the others' observations
        rng = np.random.default_rng([args.seed, i])
        obs = _Observer(flight, args.obs_noise_m, rng, seen_from, seen_until, self.frame_dt)
        first, running, last_fail = self._plans(obs, t_first, seen_until)
        if running is None:
            if last_fail is not None:
                key = last_fail.diagnostics.reason
                if args.verbose:
                    print(key, last_fail.diagnostics.tried)
                tally.reasons[key] = tally.reasons.get(key, 0) + 1
            return
        self._check(first, running)
        self._aims(flight, first, running)

    def _plans(self, obs: _Observer, t_first: float, seen_until: float) -> tuple[Any, Any, Any]:
        """Feed every prediction to the session (`planning.session.HitSession`, the arm following its
        commands exactly: from the ready pose until a plan is found, then from the running plan's
        commanded state) until contact; the first plan found, the running one and the last failed one
        (None each if none)."""
        session, tally = self.session, self.tally
        session.new_ball()
        first: Any = None
        attempts, last_fail, reach = 0, None, False
        for t in np.arange(t_first, seen_until + 1e-9, self.frame_dt):
            pred = obs.predict(float(t))
            if pred is None:
                continue
            t_plan = pred.t + self.latency  # the prediction arrives the perception latency after its frame
            if session.contact_passed(t_plan):
                break
            if first is None and attempts == 0:  # reachability as the region saw it at the first prediction
                reach = self._reachable(pred, t_plan)
                tally.n_reach += reach
            session.step(pred, session.commanded_state(t_plan))
            res, ms = session.last, session.plan_ms
            assert res is not None
            if first is None:  # a plan from the ready pose: the first, or the next after one that failed
                attempts += 1
                self._ready_plan(res, ms, session.plan_cpu_ms, attempts)
                if not res.ok:
                    last_fail = res
                    continue
                first = res
                tally.n_feasible += reach
                tally.later += reach and attempts > 1
                tally.leads.append(res.diagnostics.hit_t - t_plan)
            else:
                tally.replan_ms.append(ms)
                reason = res.diagnostics.reason
                tally.replan_reasons[reason] = tally.replan_reasons.get(reason, 0) + 1
        return first, session.running, last_fail

    def _reachable(self, pred: Any, t_plan: float) -> bool:
        """Whether the hitting region holds a candidate of `pred` for the arm at the ready pose."""
        from planning.hit_point import candidates

        spec, region, hit = self.spec, self.session.planner.region, self.session.planner.config.hit
        return bool(candidates(pred, t_plan, spec.q_ready, spec.dq_max, region, hit)[0])

    def _ready_plan(self, res: Any, ms: float, cpu_ms: float, attempts: int) -> None:
        """Tally a plan from the ready pose: the ball's first (`attempts` 1), or a retry."""
        tally = self.tally
        if attempts == 1:
            tally.plan_ms.append(ms)
            tally.plan_cpu_ms.append(cpu_ms)
            for k, v in res.diagnostics.timings_ms.items():
                tally.stages.setdefault(k, []).append(v)
            tally.n_tried.append(len(res.diagnostics.tried) + (1 if res.ok else 0))
        else:
            tally.retry_ms.append(ms)

    def _check(self, first: Any, running: Any) -> None:
        """The first plan and the one executed, checked again by the safety layer itself."""
        from robots.trajectory import JointState
        from ttbot.errors import SafetyViolation

        for plan in (first, running):
            traj = plan.trajectory
            tic = time.perf_counter()
            try:
                self.safety.check(traj, JointState(
                    t=traj.t0, names=self.spec.joint_names, q=traj.q[0], dq=traj.dq[0], ddq=traj.ddq[0],
                ))  # fmt: skip
            except SafetyViolation as exc:
                self.tally.rejected.append(exc.reason)
            self.tally.safety_ms.append(1e3 * (time.perf_counter() - tic))

    def _aims(self, flight: Any, first: Any, running: Any) -> None:
        """The open-loop aim of the executed plan and of the first."""
        from planning.racket import impact
        from prediction.physics import fly_until_table

        tally, target, racket = self.tally, self.target, self.session.planner.config.racket
        err, off = _aim(flight, running.diagnostics, target, impact, fly_until_table, racket)
        tally.aim_err.append(err if err is not None else math.inf)
        tally.offsets.append(off)
        err, off = _aim(flight, first.diagnostics, target, impact, fly_until_table, racket)
        tally.first_err.append(err if err is not None else math.inf)
        tally.first_off.append(off)

    def figures(self, n_balls: int) -> dict[str, Any]:
        """The benchmark's figures (the module docstring), in the order they are printed."""
        args, t = self.args, self.tally
        return {
            "robot": self.spec.name,
            "n": args.n,
            "seed": args.seed,
            "distribution": args.distribution,
            "target": self.target.tolist(),
            "plan_ms_p50": _pct(t.plan_ms, 50),
            "plan_ms_p99": _pct(t.plan_ms, 99),
            "plan_cpu_ms_p50": _pct(t.plan_cpu_ms, 50),
            "plan_cpu_ms_p99": _pct(t.plan_cpu_ms, 99),
            "replan_ms_p50": _pct(t.replan_ms, 50),
            "replan_ms_p99": _pct(t.replan_ms, 99),
            "lead_s": "first prediction" if args.lead_s is None else args.lead_s,
            "lead_s_median": _pct(t.leads, 50),
            "reachable_rate": t.n_reach / n_balls,
            "feasible_rate": (t.n_feasible / t.n_reach) if t.n_reach else None,
            "feasible_later": t.later,
            "retry_ms_p50": _pct(t.retry_ms, 50),
            "aim_error_m_median": _pct(t.aim_err, 50),
            "aim_error_m_p90": _pct(t.aim_err, 90),
            "contact_offset_m_median": _pct(t.offsets, 50),
            "first_plan_aim_error_m_median": _pct(t.first_err, 50),
            "first_plan_contact_offset_m_median": _pct(t.first_off, 50),
            "replans": t.replan_reasons,
            "safety_layer_rejections": len(t.rejected),
            "safety_check_ms_p50": _pct(t.safety_ms, 50),
            "stage_ms_mean": {k: float(np.mean(v)) for k, v in t.stages.items()},
            "candidates_tried_mean": float(np.mean(t.n_tried)) if t.n_tried else None,
            "planner_setup_s": self.setup_s,
            "failures": t.reasons,
        }


def _bench_plan(args: argparse.Namespace) -> int:
    from sim.launcher import launch
    from ttbot.errors import InputError

    if args.n < 1:
        raise InputError(f"--n must be >= 1, got {args.n}")
    bench = _PlanBench(args)
    balls = launch(args.distribution, args.n, args.seed)
    for i, ball in enumerate(balls):
        bench.ball(i, ball)
    out = bench.figures(len(balls))
    if args.json:
        print(json.dumps(out))
        return 0
    for k, v in out.items():
        print(f"{k}: {v}")
    return 0
