"""`MujocoDriver`: the arm in the MuJoCo world, tracking trajectories at the simulation's 1 kHz.

The sim loop calls `driver.control()` before every `mj_step` (1 ms): it reads
the arm's joints, asks the `Commander` for the reference (q_d, dq_d, ddq_d)
at the current sim time and writes the motor torques

    tau = RNEA(q_d, dq_d, ddq_d) + D dq_d + Kp (q_d - q) + Kd (dq_d - dq),

a computed-torque feed-forward (Pinocchio's recursive Newton-Euler inverse
dynamics of the commanded motion, armature included, plus the URDF's viscous
damping D) and a decoupled PD. The gains place each joint, seen as its
diagonal inertia m_i at the ready pose, at a natural frequency
`bandwidth_hz` with damping ratio `damping_ratio`: Kp = m_i w^2,
Kd = 2 zeta m_i w (Siciliano et al., "Robotics: Modelling, Planning and
Control", 2009, sec. 8.5). Torques are clipped to +-tau_max; a non-finite
torque or state engages the e-stop and writes zeros, so the actuators never
see NaN or inf. When sim time goes backwards (the world was reset for a new
trial) the driver drops its trajectory and holds the arm where it now is;
`set_state(q)` places the arm and does the same.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from robots.commander import Commander, Status
from robots.driver import Driver
from robots.kinematics import pinocchio_model
from robots.mujoco_model import joint_addresses
from robots.safety import SafetyConfig
from robots.spec import RobotSpec
from robots.trajectory import JointState, JointTrajectory
from robots.watchdog import WatchdogConfig
from ttbot.config import check_positive


@dataclass(frozen=True, kw_only=True)
class TrackingGains:
    """PD feedback design.

    Attributes:
        bandwidth_hz: closed-loop natural frequency of each joint [Hz].
        damping_ratio: closed-loop damping ratio [-].
    """

    bandwidth_hz: float = 20.0
    damping_ratio: float = 1.0

    def __post_init__(self) -> None:
        check_positive(self, "bandwidth_hz", "damping_ratio")


class MujocoDriver(Driver):
    """Drives the arm attached to a compiled MuJoCo world (see the module doc)."""

    def __init__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        spec: RobotSpec,
        *,
        gains: TrackingGains | None = None,
        safety: SafetyConfig | None = None,
        watchdog: WatchdogConfig | None = None,
    ) -> None:
        import pinocchio as pin

        self.spec = spec
        self.model, self.data = model, data
        self._qadr, self._vadr, self._act = joint_addresses(model, spec)
        self._pin, self._pdata, _ = pinocchio_model(spec)
        self.commander = Commander(spec, safety, watchdog)
        g = gains or TrackingGains()
        w = 2 * np.pi * g.bandwidth_hz
        mass = np.diag(pin.crba(self._pin, self._pdata, spec.q_ready)).copy()
        self.kp = mass * w * w
        self.kd = 2 * g.damping_ratio * mass * w
        self.saturated_steps = 0
        self._last_t = float(data.time)
        self.commander.reset(self.state())

    def state(self) -> JointState:
        """The arm's joint state at the current sim time (ddq: MuJoCo's last accelerations)."""
        d = self.data
        return JointState(
            t=float(d.time),
            names=self.spec.joint_names,
            q=d.qpos[self._qadr],
            dq=d.qvel[self._vadr],
            ddq=d.qacc[self._vadr],
            tau=d.ctrl[self._act],
        )

    def joint_positions(self) -> np.ndarray:
        """The arm's joint positions now [rad] ([m] for a rail), a view of MuJoCo's state (cheap: no copy)."""
        return self.data.qpos[self._qadr]

    def set_state(self, q: np.ndarray, dq: np.ndarray | None = None) -> None:
        """Place the arm at `q` [rad] (with speeds `dq`, default zero) and hold it there."""
        self.data.qpos[self._qadr] = q
        self.data.qvel[self._vadr] = 0.0 if dq is None else dq
        mujoco.mj_forward(self.model, self.data)
        self.commander.reset(self.state())

    def send(self, trajectory: JointTrajectory) -> None:
        self.commander.submit(trajectory, self.state())

    def stop(self) -> None:
        self.commander.stop(float(self.data.time))

    def estop(self) -> None:
        self.commander.estop(float(self.data.time))

    def release_estop(self) -> None:
        self.commander.release_estop(float(self.data.time))

    @property
    def status(self) -> Status:
        return self.commander.status

    def torque(self, t: float, state: JointState) -> np.ndarray:
        """The motor torques [N m] for `state` at time `t` [s], clipped to +-tau_max (may be non-finite
        if the state is)."""
        import pinocchio as pin

        q_d, dq_d, ddq_d = self.commander.reference(t, state)
        ff = pin.rnea(self._pin, self._pdata, q_d, dq_d, ddq_d) + self.spec.damping * dq_d
        tau = ff + self.kp * (q_d - state.q) + self.kd * (dq_d - state.dq)
        lim = self.spec.tau_max
        if np.any(np.abs(tau) > lim):
            self.saturated_steps += 1
        return np.clip(tau, -lim, lim)

    def control(self, t: float | None = None) -> np.ndarray:
        """Compute and write the motor torques for the current step; call once before each `mj_step`.

        Args:
            t: time [s]; default the sim time `data.time`.

        Returns:
            the torques written [N m].
        """
        t = float(self.data.time) if t is None else t
        if t < self._last_t:  # the world was reset (a new trial): hold where the arm now is
            self.commander.reset(self.state())
        self._last_t = t
        q, dq = self.data.qpos[self._qadr], self.data.qvel[self._vadr]
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(dq))):
            self.commander._estop = True  # the state itself is broken: no reference can be trusted
            self.commander._set("estop", "non-finite joint state", t)
            tau = np.zeros(self.spec.nq)
        else:
            tau = self.torque(t, self.state())
            if not np.all(np.isfinite(tau)):
                self.commander.estop(t, "non-finite torque")
                tau = np.zeros(self.spec.nq)
        self.data.ctrl[self._act] = tau
        return tau

    def write_torque(self, tau: np.ndarray) -> None:
        """Replace this step's motor torques [N m] (after `control`): a disturbed current loop, say.
        Non-finite torques are refused (zeros are written); the caller keeps them within the limits."""
        tau = np.asarray(tau, dtype=np.float64)
        self.data.ctrl[self._act] = tau if np.all(np.isfinite(tau)) else np.zeros(self.spec.nq)
