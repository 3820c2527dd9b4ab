"""Hit point selection, racket state at contact, IK/velocity QPs (OSQP) and Ruckig swings.

`HitPlanner(spec).plan(prediction, state, target_xy) -> PlanResult` is the entry point; the parts:
`region` (the reachable hitting region), `hit_point` (scored candidates), `racket` (mirror law and
the return's boundary problem), `ik` (OSQP QPs on the arm's kinematics, `robots.kinematics`),
`motion` (Ruckig), `stroke` (one candidate to a swing that the drivers' safety layer,
`robots.safety`, accepts), `keep_out` (the table, the floor and the net as that layer's keep-out
boxes). `session.HitSession` runs the planner one ball after another, predictions and arm states in,
the commands to send out: the planner node's loop and `ttbot bench plan`'s.
"""

from planning.planner import HitPlanner, HitPlannerConfig, PlanDiagnostics, PlanResult

__all__ = ["HitPlanner", "HitPlannerConfig", "PlanDiagnostics", "PlanResult"]
