"""What planning returns: a `Stroke` (one planned hit, the planner's running plan) or the typed failure
of the stage that stopped it, and a plan's `PlanResult` (the trajectory to send, or None) with its
`PlanDiagnostics`, made once from the stroke; `Stopwatch` times the stages."""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from planning.hit_point import CONTACT_OFFSET_M, HitCandidate
from planning.ik import PoseSolution, VelocitySolution
from planning.racket import RacketState
from robots.trajectory import JointTrajectory
from ttbot.errors import PlanningError

FloatArray = NDArray[np.float64]


@dataclass
class PlanDiagnostics:
    """What the planner decided and why.

    Attributes:
        ok: a trajectory was produced. reason: "planned", "committed", or why not.
        t_start: when the trajectory starts [s]. hit_t: contact time [s] (NaN if none).
        ball_pos, ball_vel, ball_spin: the predicted ball at contact [m], [m/s], [rad/s].
        racket_pos, racket_normal, racket_vel: racket centre [m], blade normal, velocity [m/s] at contact.
        ball_vel_out: the ball just after contact [m/s]. landing: predicted landing (x, y) [m].
        net_clearance_m: ball bottom above the net [m]. q_hit, dq_hit: hit state [rad], [rad/s].
        score, score_terms: the chosen candidate's score and its terms.
        tried: each candidate tried before, "t=...: why it failed".
        ik_iterations, aim_iterations: iterations of the chosen solve.
        timings_ms: wall time of each stage [ms].
    """

    ok: bool = False
    reason: str = ""
    t_start: float = math.nan
    hit_t: float = math.nan
    ball_pos: list[float] = field(default_factory=list)
    ball_vel: list[float] = field(default_factory=list)
    ball_spin: list[float] = field(default_factory=list)
    racket_pos: list[float] = field(default_factory=list)
    racket_normal: list[float] = field(default_factory=list)
    racket_vel: list[float] = field(default_factory=list)
    ball_vel_out: list[float] = field(default_factory=list)
    landing: list[float] = field(default_factory=list)
    net_clearance_m: float = math.nan
    q_hit: list[float] = field(default_factory=list)
    dq_hit: list[float] = field(default_factory=list)
    score: float = math.nan
    score_terms: dict[str, float] = field(default_factory=dict)
    tried: list[str] = field(default_factory=list)
    ik_iterations: int = 0
    aim_iterations: int = 0
    timings_ms: dict[str, float] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """A JSON-ready copy."""
        return asdict(self)


@dataclass
class PlanResult:
    """A plan: the trajectory to send (None if no plan) and its diagnostics."""

    trajectory: JointTrajectory | None
    diagnostics: PlanDiagnostics

    @property
    def ok(self) -> bool:
        """Whether there is a trajectory to send."""
        return self.trajectory is not None


class NotInTime(PlanningError):
    """From rest, even the fastest motion to the region cell's seed or to the hit pose, at rest, takes
    longer than `precheck_factor` times the time to the hit (the quick tests a and b)."""


class AimFailed(PlanningError):
    """No racket state lands the ball on the target (`planning.racket.aim`)."""


class IKFailed(PlanningError):
    """The racket pose at contact was reached from none of the IK seeds."""


class HitVelocityUnreachable(PlanningError):
    """The racket velocity at contact needs joint speeds beyond the limits."""


class SafetyRejected(PlanningError):
    """The drivers' safety layer rejected the sampled trajectory (with the planner's margin)."""


STAGES = ("candidates", "precheck", "aim", "ik", "velocity", "motion", "check")  # a plan's, in order


class Stopwatch:
    """Wall time [s] per named stage, summed over its uses: `with watch("ik"): ...`; the stages named
    at construction start at 0 (so that a stage never reached reads 0 rather than missing)."""

    def __init__(self, *stages: str) -> None:
        self.seconds: dict[str, float] = dict.fromkeys(stages, 0.0)

    @contextmanager
    def __call__(self, stage: str) -> Iterator[None]:
        tic = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[stage] = self.seconds.get(stage, 0.0) + time.perf_counter() - tic

    def ms(self) -> dict[str, float]:
        """The stages' times [ms]."""
        return {k: 1e3 * v for k, v in self.seconds.items()}


@dataclass(frozen=True)
class Stroke:
    """One planned hit: what `StrokePlanner.plan` found for a candidate, and the planner's running plan.

    Attributes:
        candidate: the hit candidate (time [s], the predicted ball at contact, score).
        spin_in: the ball's spin at contact [rad/s] (`spin_at`).
        racket: the racket state at contact and the return it gives.
        pose: the arm's configuration at contact. velocity: its joint velocity at contact.
        t_start: when the trajectory takes effect [s]. hit_t: the contact time [s].
        trajectory: the checked joint trajectory (approach, follow-through, return).
        note: how it was found when not at the first try (e.g. "the return was raised ..."), or "".
    """

    candidate: HitCandidate
    spin_in: FloatArray
    racket: RacketState
    pose: PoseSolution
    velocity: VelocitySolution
    t_start: float
    hit_t: float
    trajectory: JointTrajectory
    note: str = ""

    def diagnostics(self, reason: str, tried: list[str], timings_ms: dict[str, float]) -> PlanDiagnostics:
        """This stroke as a plan's diagnostics, with `reason` ("planned", "kept", "committed"), the
        candidates `tried` before it and the stages' times."""
        c, rs = self.candidate, self.racket
        return PlanDiagnostics(
            ok=True,
            reason=reason,
            t_start=self.t_start,
            hit_t=self.hit_t,
            ball_pos=c.ball_pos.tolist(),
            ball_vel=c.ball_vel.tolist(),
            ball_spin=self.spin_in.tolist(),
            racket_pos=(c.ball_pos - CONTACT_OFFSET_M * rs.normal).tolist(),
            racket_normal=rs.normal.tolist(),
            racket_vel=rs.velocity.tolist(),
            ball_vel_out=rs.ball_vel_out.tolist(),
            landing=rs.landing.tolist(),
            net_clearance_m=rs.net_clearance_m,
            q_hit=self.pose.q.tolist(),
            dq_hit=self.velocity.dq.tolist(),
            score=c.score,
            score_terms=dict(c.terms),
            tried=list(tried),
            ik_iterations=self.pose.iterations,
            aim_iterations=rs.iterations,
            timings_ms=dict(timings_ms),
        )
