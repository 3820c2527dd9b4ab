"""The arm on Zenoh: `Bridge` serves a MuJoCo arm as a robot, `ZenohDriver` is its client.

The bridge is the stand-in for a hardware bridge (a vendor-SDK program next
to a real arm's controller) and speaks the same protocol. Keys, under the
prefix (default `tt`):

* `<prefix>/arm/command`  JointTrajectory, client -> bridge. Times in the
  bridge's clock (`JointState.t`); each one replaces the current trajectory
  once it is accepted (see "What is checked"); a rejected one leaves the arm
  on its current course.
* `<prefix>/arm/control`  ArmCommand, client -> bridge: `estop` (always
  wins, latched), `stop` (brake to rest, later commands accepted), `resume`
  (release the e-stop; only at rest).
* `<prefix>/arm/state`    JointState, bridge -> clients, every
  1 / `state_rate_hz` of the bridge's clock (default 500 Hz).
* `<prefix>/heartbeat`    Heartbeat from node "bridge", at `status_rate_hz`
  (10 Hz) and at once on every change: status text
  "<mode>; <reason>; accepted=<n>; rejected=<m>", mode one of hold,
  tracking, stopping, estop; a rejection reads "rejected; <why>; ...".

What is checked. Nothing that arrives can stop the loop or move the arm
unchecked: each command's payload is bounded in size (that of a trajectory of
`max_samples` samples), decoded, bounded (`max_samples`, `max_duration_s`, a
start no more than `max_start_ahead_s` ahead of the bridge's clock) and then
checked by the safety layer (`robots.safety`: limits at the samples and on the
interpolated path between them, the table's keep-out zones,
`planning.keep_out`) in a checker thread, off the 1 kHz loop; the loop gets
the verdict and checks only the start against the state of the moment
(`Commander.submit_checked`). Every refusal, whatever the cause (malformed or
truncated payload, non-finite values, out of bounds, unsafe, superseded by
newer commands while more than `max_pending_commands` waited, an unknown or
malformed control, an exception while checking), is counted in `rejected` and its reason heartbeated. A
command's check costs time linear in its sample count and bounded whatever its
duration, so the checker keeps up with the planner's strokes (about 1 s long,
200 samples).

Stale commands: a trajectory that runs out while the arm moves, or no
command for `command_timeout_s` (2 s) while it moves, makes the bridge brake
to rest with Ruckig within the arm's limits and say why in its heartbeat;
so does a state older than `state_timeout_s` on hardware. The MuJoCo arm is
stepped at 1 kHz, paced to wall-clock time; on hardware the 1 kHz loop is
the robot controller's, and the bridge hands it trajectories.
"""

from __future__ import annotations

import logging
import queue
import threading
import time

import zenoh

from planning.keep_out import table_safety
from robots.commander import Status
from robots.driver import Driver
from robots.safety import CheckedTrajectory, SafetyConfig, SafetyLayer
from robots.spec import RobotSpec
from robots.trajectory import JointState, JointTrajectory
from ttbot import messages
from ttbot.errors import DecodeError, RobotError, SafetyViolation, TransportError
from ttbot.messages import ArmCommand, Heartbeat
from ttbot.nodes.bridge_checker import BridgeConfig, CommandChecker, Rejection
from ttbot.transport import Bus

log = logging.getLogger("ttbot.bridge")

CONTROL_COMMANDS = ("estop", "stop", "resume")


def status_text(s: Status) -> str:
    """The heartbeat text of a status."""
    return f"{s.mode}; {s.reason}; accepted={s.accepted}; rejected={s.rejected}"


def parse_status(text: str, t: float = 0.0) -> Status:
    """The `Status` in a bridge heartbeat's text; `RobotError` if it is not one."""
    parts = text.split("; ")
    try:
        mode, reason, acc, rej = parts[0], "; ".join(parts[1:-2]), parts[-2], parts[-1]
        return Status(mode, reason, t, accepted=int(acc.split("=")[1]), rejected=int(rej.split("=")[1]))
    except (IndexError, ValueError) as exc:
        raise RobotError(f"not a bridge status: {text!r}") from exc


class Bridge:
    """Serves the MuJoCo arm of `spec` on `bus` (see the module doc).

    Three kinds of threads meet here. Zenoh's deliver the messages: a command's payload is queued
    for the checker (or rejected at once when too big), a control is decoded.
    The checker thread (`run` starts it) turns each payload into a verdict, a `CheckedTrajectory`
    or a `Rejection`; it alone uses the commander's safety layer's kinematics. The loop thread
    (`run`) applies controls and verdicts in order of arrival and alone touches the commander,
    the driver and the world; it never waits on the others.
    """

    def __init__(self, spec: RobotSpec, bus: Bus, config: BridgeConfig | None = None) -> None:
        from robots.mujoco_driver import MujocoDriver
        from sim.world import build_world

        self.spec, self.bus = spec, bus
        self.config = config or BridgeConfig()
        self.world = build_world(robot=spec)
        self.driver = MujocoDriver(self.world.model, self.world.data, spec, safety=table_safety())
        self.driver.set_state(spec.q_ready)
        self.commander = self.driver.commander
        self._verdicts: queue.Queue[ArmCommand | CheckedTrajectory | Rejection] = queue.Queue()
        self.checker = CommandChecker(
            spec, self.commander.safety, self.config, self._verdicts.put, self.world.t
        )
        self.commands_received = 0  # payloads that reached this bridge on arm/command, good or bad [-]
        self.controls_received = 0  # and on arm/control [-]
        self._subscribers = [
            bus.session.declare_subscriber(bus.key("command"), self._on_command),
            bus.session.declare_subscriber(bus.key("arm_control"), self._on_control),
        ]
        self.state_pub = bus.publisher("state")
        self.heartbeat_pub = bus.publisher("heartbeat")
        self._seq = 0
        self._last_mode_reason = ""
        self.published_states = 0
        self.overruns = 0

    def _on_command(self, sample: zenoh.Sample) -> None:
        """A Zenoh thread: queue a command's payload for the checker, or reject it at once (too big)."""
        self.commands_received += 1
        self.checker.offer(len(sample.payload), sample.payload.to_bytes)

    def _on_control(self, sample: zenoh.Sample) -> None:
        """A Zenoh thread: decode a control for the loop (a malformed one is a rejection)."""
        self.controls_received += 1
        try:
            self._verdicts.put(messages.decode(sample.payload.to_bytes(), ArmCommand))
        except DecodeError as exc:
            self._verdicts.put(Rejection(f"malformed control: {exc}"))

    def _beat(self, text: str) -> None:
        self._seq += 1
        self.heartbeat_pub.put(Heartbeat(t=self.world.t, node="bridge", seq=self._seq, status=text))

    def _apply(self, item: ArmCommand | CheckedTrajectory | Rejection) -> str | None:
        """Apply one control or verdict; the reason if it is a refusal (counted), else None."""
        t = self.world.t
        if isinstance(item, Rejection):
            self.commander.reject()
            return item.reason
        if isinstance(item, CheckedTrajectory):
            try:
                self.commander.submit_checked(item, self.driver.state())
            except SafetyViolation as exc:  # counted by the commander
                return exc.reason
            return None
        if item.command == "estop":
            self.commander.estop(t, f"e-stop: {item.reason or 'requested'}")
        elif item.command == "stop":
            self.commander.stop(t, f"stop: {item.reason or 'requested'}")
        elif item.command == "resume":
            try:
                self.driver.release_estop()
            except RobotError as exc:
                self.commander.reject()
                return str(exc)
        else:
            why = f"unknown arm control {item.command!r} (known: {', '.join(CONTROL_COMMANDS)})"
            self.commander.reject()
            return why
        return None

    def _apply_inputs(self) -> None:
        """Apply every control and verdict that arrived; heartbeat the last refusal among them."""
        refused = None
        while True:
            try:
                item = self._verdicts.get_nowait()
            except queue.Empty:
                break
            try:
                reason = self._apply(item)
            except Exception as exc:  # the loop outlives any input; the traceback is logged
                log.exception("bridge: applying an input failed")
                reason = f"input failed: {type(exc).__name__}: {exc}"
                self.commander.reject()
            if reason is not None:
                refused = reason
        if refused is not None:
            s = self.commander.status
            self._beat(f"rejected; {refused}; accepted={s.accepted}; rejected={s.rejected}")

    def step(self) -> None:
        """One 1 ms control cycle: apply what arrived, drive the arm, step the physics, publish."""
        dt = float(self.world.model.opt.timestep)
        self._apply_inputs()
        self.driver.control()
        self.world.step()
        self.checker.now = self.world.t
        k = int(round(self.world.t / dt))
        per_state = max(1, int(round(1.0 / (self.config.state_rate_hz * dt))))
        if k % per_state == 0:
            self.state_pub.put(self.driver.state())
            self.published_states += 1
        per_status = max(1, int(round(1.0 / (self.config.status_rate_hz * dt))))
        text = status_text(self.driver.status)
        mode_reason = text.split("; accepted=")[0]
        if k % per_status == 0 or mode_reason != self._last_mode_reason:
            self._beat(text)
            self._last_mode_reason = mode_reason

    def run(self, stop: threading.Event, duration_s: float | None = None) -> None:
        """Serve until `stop` is set (or `duration_s` of bridge time has passed); commands are
        checked in a second thread meanwhile."""
        done = threading.Event()
        checker = threading.Thread(target=self.checker.run, args=(done,), name="bridge-check", daemon=True)
        checker.start()
        try:
            self._serve(stop, duration_s)
        finally:
            done.set()
            checker.join()

    def _serve(self, stop: threading.Event, duration_s: float | None) -> None:
        self._beat(status_text(self.driver.status))
        wall0, sim0 = time.perf_counter(), self.world.t
        while not stop.is_set() and (duration_s is None or self.world.t - sim0 < duration_s):
            self.step()
            if self.config.realtime:
                ahead = (self.world.t - sim0) - (time.perf_counter() - wall0)
                if ahead > 0.001:
                    time.sleep(ahead)
                elif ahead < -0.05:
                    self.overruns += 1
                    wall0 = time.perf_counter() - (self.world.t - sim0)  # do not race to catch up


class ZenohDriver(Driver):
    """The client side: an arm served on Zenoh by a `Bridge` or a hardware bridge.

    `send` checks the trajectory with the safety layer against the latest state before publishing it
    (the bridge checks again and has the last word; its verdict arrives in its heartbeat, `status`);
    `safety` defaults to the table's rules, as the bridge's.
    """

    def __init__(self, spec: RobotSpec, bus: Bus, safety: SafetyConfig | None = None) -> None:
        self.spec, self.bus = spec, bus
        self.safety = SafetyLayer(spec, safety or table_safety())
        self._states = bus.latest("state", JointState)
        self._beats = bus.queue("heartbeat", Heartbeat)
        self._cmd = bus.publisher("command")
        self._ctl = bus.publisher("arm_control")
        self._state: JointState | None = None
        self._status = Status("hold", "no heartbeat from the bridge yet", 0.0)
        self._lock = threading.Lock()

    def _poll(self) -> None:
        s = self._states.latest()
        if s is not None:
            if s.names != self.spec.joint_names:
                raise RobotError(f"the bridge serves joints {s.names}, not {self.spec.joint_names}")
            self._state = s
        for beat in self._beats.drain():
            if beat.node == "bridge":
                self._status = parse_status(beat.status, beat.t)

    def wait_for_state(self, timeout_s: float = 5.0) -> JointState:
        """Wait (wall time) for the first state from the bridge; `TransportError` on timeout."""
        end = time.perf_counter() + timeout_s
        while time.perf_counter() < end:
            self._poll()
            if self._state is not None:
                return self._state
            time.sleep(0.002)
        raise TransportError(
            f"no joint state on {self._states.key} within {timeout_s} s; is a bridge running?"
        )

    def state(self) -> JointState:
        with self._lock:
            self._poll()
            if self._state is None:
                raise RobotError(f"no joint state received on {self._states.key} yet")
            return self._state

    def send(self, trajectory: JointTrajectory) -> None:
        state = self.state()
        if self._status.mode == "estop":
            raise SafetyViolation("e-stop engaged at the bridge: commands are refused until resume")
        self.safety.check(trajectory, state)
        self._cmd.put(trajectory)

    def _control(self, command: str, reason: str) -> None:
        t = self._state.t if self._state is not None else 0.0
        self._ctl.put(ArmCommand(t=t, command=command, reason=reason))

    def stop(self) -> None:
        self._control("stop", "client stop")

    def estop(self) -> None:
        self._control("estop", "client e-stop")

    def release_estop(self) -> None:
        self._control("resume", "client release")

    @property
    def status(self) -> Status:
        """The bridge's last reported status."""
        with self._lock:
            self._poll()
            return self._status
