"""The watchdog's rules and the stop it commands: decelerate to rest within the limits, with Ruckig.

`braking_trajectory` uses Ruckig's velocity-control interface: from the
current reference (q, dq, ddq) it computes the time-optimal, jerk-limited
profile to zero velocity and zero acceleration under `ddq_max` and `dddq_max`
(Berscheid and Kroeger, "Jerk-limited Real-time Trajectory Generation with
Arbitrary Target States", RSS 2021). Position limits are not part of that
problem: from full speed the KR 6 needs about 0.16 s to stop, and 0.45 rad
on A1-A3 (0.75 rad on A6), which the planner's margins to the joint limits
must leave.

`Watchdog.stale(t, ...)` says why the commands or the state have gone stale:

* the active trajectory ran out while still moving (its last sample has a
  non-zero velocity: a streaming client stopped streaming);
* no command for `command_timeout_s` while the arm is moving;
* no fresh state for `state_timeout_s` (a hardware bridge whose robot stopped
  reporting; in simulation the state is always fresh).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robots.spec import RobotSpec
from robots.trajectory import JointTrajectory
from ttbot.config import check_positive
from ttbot.errors import RobotError


@dataclass(frozen=True, kw_only=True)
class WatchdogConfig:
    """When commands or state count as stale.

    Attributes:
        command_timeout_s: longest time without a new command while the arm moves [s]. Longer than
            the planner's longest stroke (approach, follow-through and return to rest: up to 1.27 s
            after its command, `bench plan` amateur seed 0), so that a stroke that ends at rest is not
            cut by its own silence; a client streaming short segments is caught by the first rule.
        state_timeout_s: longest age of the measured state [s].
        moving_speed: a joint faster than this counts as moving [rad/s].
        sample_dt_s: sampling of the braking trajectory [s].
    """

    command_timeout_s: float = 2.0
    state_timeout_s: float = 0.05
    moving_speed: float = 1e-3
    sample_dt_s: float = 0.002

    def __post_init__(self) -> None:
        check_positive(self, "command_timeout_s", "state_timeout_s", "moving_speed", "sample_dt_s")


def braking_trajectory(
    spec: RobotSpec, t0: float, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray, sample_dt_s: float = 0.002
) -> JointTrajectory:
    """The time-optimal jerk-limited stop from (q, dq, ddq) at time `t0` [s] (see the module doc)."""
    from ruckig import ControlInterface, InputParameter, Result, Ruckig, Trajectory

    n = spec.nq
    q, dq, ddq = (np.asarray(a, dtype=np.float64).reshape(n) for a in (q, dq, ddq))
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(dq)) and np.all(np.isfinite(ddq))):
        raise RobotError("cannot brake from a non-finite state")
    inp = InputParameter(n)
    inp.control_interface = ControlInterface.Velocity
    inp.current_position = q.tolist()
    inp.current_velocity = dq.tolist()
    inp.current_acceleration = np.clip(ddq, -spec.ddq_max, spec.ddq_max).tolist()
    inp.target_velocity = [0.0] * n
    inp.target_acceleration = [0.0] * n
    inp.max_velocity = np.maximum(spec.dq_max, np.abs(dq)).tolist()
    inp.max_acceleration = spec.ddq_max.tolist()
    inp.max_jerk = spec.dddq_max.tolist()
    traj = Trajectory(n)
    result = Ruckig(n).calculate(inp, traj)
    if result not in (Result.Working, Result.Finished):
        raise RobotError(f"Ruckig could not compute a stop: {result}")
    duration = float(traj.duration)
    k = max(2, int(np.ceil(duration / sample_dt_s)) + 1)
    times = np.linspace(0.0, max(duration, sample_dt_s), k)
    samples = [traj.at_time(float(t)) for t in times]
    qs, vs, acc = (np.array([s[i] for s in samples]) for i in range(3))
    vs[-1] = 0.0
    acc[-1] = 0.0
    return JointTrajectory(t0=t0, names=spec.joint_names, times=times, q=qs, dq=vs, ddq=acc)


class Watchdog:
    """Tracks when the last command and the last state arrived, and says when they went stale."""

    def __init__(self, config: WatchdogConfig | None = None) -> None:
        self.config = config or WatchdogConfig()
        self.last_command_t: float | None = None
        self.last_state_t: float | None = None

    def command(self, t: float) -> None:
        """A command arrived at time `t` [s]."""
        self.last_command_t = t

    def state(self, t: float) -> None:
        """A state measured at time `t` [s] arrived."""
        self.last_state_t = t

    def stale(self, t: float, active: JointTrajectory | None, dq_ref: np.ndarray) -> str | None:
        """Why commands or state are stale at time `t` [s] (None when they are not)."""
        c = self.config
        moving = bool(np.any(np.abs(dq_ref) > c.moving_speed))
        if self.last_state_t is not None and t - self.last_state_t > c.state_timeout_s:
            return f"state stale: last state {t - self.last_state_t:.3f} s old (limit {c.state_timeout_s} s)"
        if not moving:
            return None
        # a trajectory that ends at rest has simply finished (the reference a step before its end
        # still moves a little); one that ends moving has run out
        if active is not None and t > active.t_end and np.any(np.abs(active.dq[-1]) > c.moving_speed):
            return f"commands stale: the trajectory ended at t = {active.t_end:.3f} s while moving"
        if self.last_command_t is not None and t - self.last_command_t > c.command_timeout_s:
            age = t - self.last_command_t
            return f"commands stale: no command for {age:.3f} s while moving (limit {c.command_timeout_s} s)"
        return None
