"""The bridge's command checker: what a command must pass before it can move anything.

A command's payload is bounded in size (that of a trajectory of `max_samples` samples), decoded,
bounded (`admit`: `max_samples`, `max_duration_s`, a start no more than `max_start_ahead_s` ahead of
the bridge's clock) and checked by the safety layer along its whole path (`SafetyLayer.check_path`),
in the checker's own thread, off the 1 kHz loop (`ttbot.nodes.bridge`), which gets the verdict: a
`CheckedTrajectory`, or a `Rejection` and why.
"""

from __future__ import annotations

import logging
import queue
import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from robots.safety import CheckedTrajectory, SafetyLayer
from robots.spec import RobotSpec
from robots.trajectory import JointTrajectory
from ttbot import messages
from ttbot.config import check, check_positive
from ttbot.errors import DecodeError, SafetyViolation

log = logging.getLogger("ttbot.bridge")


@dataclass(frozen=True, kw_only=True)
class BridgeConfig:
    """Rates of the bridge and the bounds of the commands it takes.

    Attributes:
        state_rate_hz: JointState publication rate [Hz] (bridge clock).
        status_rate_hz: heartbeat rate [Hz].
        realtime: pace the simulation to wall-clock time (False: as fast as it goes).
        max_duration_s: longest trajectory accepted, first to last sample [s] (the planner's
            strokes, to the hit and back to the ready pose, last about 1 s).
        max_samples: most samples in a trajectory [-] (a planner stroke has about 200, sampled
            every 5 ms); it also bounds the payload decoded.
        max_start_ahead_s: latest start accepted, after the bridge's clock [s] (a client plans from
            the latest state, so its trajectories start at most its latency ahead).
        max_pending_commands: most commands waiting to be checked [-]; when one more arrives, the
            oldest is rejected as superseded (each command replaces the previous one anyway).
    """

    state_rate_hz: float = 500.0
    status_rate_hz: float = 10.0
    realtime: bool = True
    max_duration_s: float = 30.0
    max_samples: int = 20_000
    max_start_ahead_s: float = 1.0
    max_pending_commands: int = 4

    def __post_init__(self) -> None:
        check_positive(self, "state_rate_hz", "status_rate_hz", "max_duration_s", "max_start_ahead_s")
        check(self.max_samples >= 1, self, "max_samples", "at least 1", self.max_samples)
        pending = self.max_pending_commands
        check(pending >= 1, self, "max_pending_commands", "at least 1", pending)


def admit(traj: JointTrajectory, now: float, config: BridgeConfig) -> None:
    """Raise `SafetyViolation` unless `traj` lies within the bridge's bounds (`config`) at the
    bridge's time `now` [s]: its sample count, its duration and how far ahead it starts."""
    if traj.times.size > config.max_samples:
        raise SafetyViolation(
            f"trajectory has {traj.times.size} samples, over max_samples {config.max_samples}"
        )
    if not traj.duration <= config.max_duration_s:
        raise SafetyViolation(
            f"trajectory lasts {traj.duration:.6g} s, over max_duration_s {config.max_duration_s} s"
        )
    if not traj.t0 - now <= config.max_start_ahead_s:
        raise SafetyViolation(
            f"trajectory starts at t = {traj.t0:.6g} s, more than max_start_ahead_s "
            f"{config.max_start_ahead_s} s after now ({now:.3f} s)"
        )


def trajectory_payload_bytes(spec: RobotSpec, samples: int) -> int:
    """The wire size [bytes] of a trajectory of `spec`'s joints with `samples` samples: each sample
    adds the same number of bytes to the encoding of one."""

    def at_rest(k: int) -> JointTrajectory:
        z = np.zeros((k, spec.nq))
        return JointTrajectory(0.0, spec.joint_names, np.arange(k, dtype=np.float64), z, z, z)

    one, two = len(messages.encode(at_rest(1))), len(messages.encode(at_rest(2)))
    return one + (samples - 1) * (two - one)


@dataclass(frozen=True)
class Rejection:
    """A command or control refused before it reached the commander, and why."""

    reason: str


class CommandChecker:
    """Turns command payloads into verdicts, in order, off the loop.

    Zenoh's threads `offer` each payload: too big, it is rejected at once; else it waits, at most
    `max_pending_commands` of them (the oldest is superseded by a newer one). The checker thread
    (`run`) turns each into a verdict from the bridge's time `now` [s], which the loop sets as it
    steps, and hands it to `put`; it alone uses the safety layer's kinematics.
    """

    def __init__(
        self,
        spec: RobotSpec,
        safety: SafetyLayer,
        config: BridgeConfig,
        put: Callable[[CheckedTrajectory | Rejection], None],
        now: float,
    ) -> None:
        self.safety, self.config, self._put = safety, config, put
        self.max_payload_bytes = trajectory_payload_bytes(spec, config.max_samples)
        self.now = now  # the bridge's clock [s] as the loop last stepped it
        self._pending: queue.Queue[bytes] = queue.Queue(maxsize=config.max_pending_commands)

    def offer(self, size: int, payload: Callable[[], bytes]) -> None:
        """A Zenoh thread: queue a command's payload of `size` bytes (read by `payload()` only if it is
        not too big), or reject it at once."""
        if size > self.max_payload_bytes:
            why = f"command of {size} bytes, over the {self.max_payload_bytes} of max_samples samples"
            self._put(Rejection(why))
            return
        data = payload()
        while True:  # the newest command goes in; when too many wait, the oldest is superseded
            try:
                self._pending.put_nowait(data)
                return
            except queue.Full:
                try:
                    self._pending.get_nowait()
                except queue.Empty:
                    continue
                self._put(Rejection("superseded: newer commands arrived before it was checked"))

    def run(self, done: threading.Event) -> None:
        """The checker thread: a verdict for each pending command, until `done` is set."""
        while not done.is_set():
            try:
                payload = self._pending.get(timeout=0.05)
            except queue.Empty:
                continue
            self._put(self.verdict(payload, self.now))

    def verdict(self, payload: bytes, now: float) -> CheckedTrajectory | Rejection:
        """What a command's `payload` should do at the bridge's time `now` [s]: the trajectory
        checked from `now` on, or why it is refused; never an exception."""
        try:
            traj = messages.decode(payload, JointTrajectory)
            admit(traj, now, self.config)
            return self.safety.check_path(traj, now)
        except DecodeError as exc:
            return Rejection(f"malformed command: {exc}")
        except SafetyViolation as exc:
            return Rejection(exc.reason)
        except Exception as exc:  # whatever a payload provokes is its rejection; the traceback is logged
            log.exception("bridge: checking a command failed")
            return Rejection(f"command check failed: {type(exc).__name__}: {exc}")
