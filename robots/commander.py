"""What the arm should do now: the accepted trajectory, a stop, or the e-stop; shared by every driver.

A `Commander` owns the safety layer (`robots.safety`: the robot's limits always,
the keep-out boxes its `SafetyConfig` holds) and the watchdog. Drivers hand it new
trajectories (`submit`, checked by the safety layer against the current
state; or `submit_checked`, a trajectory the safety layer checked off the
control loop, whose start alone is checked against the current state), stop
requests and e-stops, and ask it each control cycle for the reference
(q, dq, ddq) at time t (`reference`). `reject` counts a command refused
before it reached the commander (a bridge's undecodable or oversized
message), so that `status` counts every refusal. Precedence, highest first:
the e-stop (latched until `release_estop`, which needs the arm at rest),
then the watchdog's stop, then an operator `stop`, then the last accepted
trajectory, else holding the last reference. Every stop is a Ruckig
deceleration within the limits (`robots.watchdog.braking_trajectory`);
each change of mode is logged and kept in `status`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from robots.safety import CheckedTrajectory, SafetyConfig, SafetyLayer
from robots.spec import RobotSpec
from robots.trajectory import JointState, JointTrajectory
from robots.watchdog import Watchdog, WatchdogConfig, braking_trajectory
from ttbot.errors import RobotError, SafetyViolation

log = logging.getLogger("robots")

MODES = ("hold", "tracking", "stopping", "estop")


@dataclass(frozen=True)
class Status:
    """The commander's mode ("hold", "tracking", "stopping", "estop"), why, and since when [s]."""

    mode: str
    reason: str
    since: float
    rejected: int = 0
    accepted: int = 0


class Commander:
    """Arbitrates trajectories, stops and the e-stop for one arm (see the module doc)."""

    def __init__(
        self,
        spec: RobotSpec,
        safety: SafetyConfig | None = None,
        watchdog: WatchdogConfig | None = None,
    ) -> None:
        self.spec = spec
        self.safety = SafetyLayer(spec, safety)
        self.watchdog = Watchdog(watchdog)
        self._active: JointTrajectory | None = None
        self._hold: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._ref = (np.zeros(spec.nq), np.zeros(spec.nq), np.zeros(spec.nq))
        self._estop = False
        self._status = Status("hold", "started", 0.0)
        self._counts = [0, 0]

    @property
    def status(self) -> Status:
        """The current mode and its reason."""
        s = self._status
        return Status(s.mode, s.reason, s.since, rejected=self._counts[0], accepted=self._counts[1])

    def _set(self, mode: str, reason: str, t: float) -> None:
        if mode != self._status.mode or reason != self._status.reason:
            (log.warning if mode in ("stopping", "estop") else log.info)(
                "%s: %s at t = %.3f s", mode, reason, t
            )
        self._status = Status(mode, reason, t)

    def reset(self, state: JointState) -> None:
        """Hold the measured state (at start-up, or after the world was reset)."""
        self._active = None
        self._hold = (state.q.copy(), np.zeros(self.spec.nq), np.zeros(self.spec.nq))
        self._ref = self._hold
        self.watchdog.state(state.t)
        self._set("estop" if self._estop else "hold", "holding the measured state", state.t)

    def submit(self, traj: JointTrajectory, state: JointState) -> None:
        """Accept `traj` from now on, or raise `SafetyViolation` (the e-stop rejects everything)."""
        self._refuse_under_estop()
        try:
            self.safety.check(traj, state)
        except SafetyViolation:
            self._counts[0] += 1
            raise
        self._accept(traj, state)

    def submit_checked(self, checked: CheckedTrajectory, state: JointState) -> None:
        """Accept a trajectory this commander's safety layer checked from `checked.t_from` on
        (`SafetyLayer.check_path`, off the control loop), checking its start against `state`; raise
        `SafetyViolation` like `submit`, also when it was checked from later than now."""
        if checked.layer is not self.safety:
            raise RobotError("the trajectory was checked by another safety layer than this commander's")
        self._refuse_under_estop()
        try:
            if checked.t_from > state.t:
                raise SafetyViolation(
                    f"trajectory checked from t = {checked.t_from:.3f} s, later than now ({state.t:.3f} s)"
                )
            self.safety.check_start(checked.trajectory, state)
        except SafetyViolation:
            self._counts[0] += 1
            raise
        self._accept(checked.trajectory, state)

    def reject(self) -> None:
        """Count a command refused before it reached the commander (its sender reports why)."""
        self._counts[0] += 1

    def _refuse_under_estop(self) -> None:
        if self._estop:
            self._counts[0] += 1
            raise SafetyViolation("e-stop engaged: commands are refused until release_estop()")

    def _accept(self, traj: JointTrajectory, state: JointState) -> None:
        self._counts[1] += 1
        self._active = traj
        self._hold = None
        self.watchdog.command(state.t)
        self._set("tracking", "trajectory accepted", state.t)

    def _brake(self, t: float, mode: str, reason: str) -> None:
        q, dq, ddq = self._ref
        self._active = braking_trajectory(self.spec, t, q, dq, ddq, self.watchdog.config.sample_dt_s)
        self._hold = None
        self._set(mode, reason, t)

    def stop(self, t: float, reason: str = "stop requested") -> None:
        """Decelerate to rest within the limits; later commands are accepted again."""
        if not self._estop:
            self._brake(t, "stopping", reason)

    def estop(self, t: float, reason: str = "e-stop") -> None:
        """Decelerate to rest at once and refuse every command until `release_estop`."""
        if not self._estop:
            self._estop = True
            self._brake(t, "estop", reason)

    def release_estop(self, t: float) -> None:
        """Release the e-stop; only allowed with the reference at rest."""
        if np.any(np.abs(self._ref[1]) > self.watchdog.config.moving_speed):
            raise RobotError("cannot release the e-stop while the arm is still braking")
        self._estop = False
        self._set("hold", "e-stop released", t)

    def reference(self, t: float, state: JointState) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The reference (q [rad], dq [rad/s], ddq [rad/s^2]) at time `t` [s], given the latest `state`."""
        self.watchdog.state(state.t)
        if self._hold is None and self._active is None:
            self.reset(state)
        if self._status.mode == "tracking":
            reason = self.watchdog.stale(t, self._active, self._ref[1])
            if reason is not None:
                self._brake(t, "stopping", reason)
        elif self._status.mode != "estop":
            reason = self.watchdog.stale(t, None, self._ref[1])
            if reason is not None and reason.startswith("state"):
                self._brake(t, "stopping", reason)
        if self._active is not None:
            q, dq, ddq = self._active.sample(t)
            if t >= self._active.t_end:
                if np.all(np.abs(dq) <= self.watchdog.config.moving_speed):
                    self._hold = (q, np.zeros_like(dq), np.zeros_like(ddq))
                    self._active = None
                    if self._status.mode in ("tracking", "stopping"):
                        self._set("hold", "trajectory finished", t)
                else:
                    ddq = np.zeros_like(ddq)
        else:
            assert self._hold is not None
            q, dq, ddq = self._hold
        self._ref = (q, dq, ddq)
        return q.copy(), dq.copy(), ddq.copy()
