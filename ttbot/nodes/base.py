"""What every node shares: the lockstep loop, readiness, heartbeats and shutdown (its configuration:
`ttbot.nodes.config`)."""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter
from collections.abc import Callable
from typing import Any, NoReturn, TypeVar

from ttbot.errors import TransportError, TTBotError
from ttbot.messages import Ack, TrialInfo
from ttbot.nodes.config import NodeConfig
from ttbot.nodes.liveness import FAILED, WAIT_SLICE_S, Beat
from ttbot.transport import Bus, Latest, Queue

T = TypeVar("T")

log = logging.getLogger("ttbot.nodes")


class NodeStopped(TTBotError):
    """The node was asked to stop while it waited for an upstream message (not a failure)."""


class LockstepNode:
    """A node that answers each upstream `Ack` (or `FrameSet`) with its results and its own `Ack`.

    Subclasses set `name`, declare their subscriptions in `__init__` (before `ready()`) and implement
    `step(upstream) -> bool` (True when they published a result for that frame).

    While it runs, the node heartbeats (`ttbot.nodes.liveness`). A message it cannot handle (a corrupt
    image, a prediction too short to plan on) does not end a free-running node: it is dropped, counted in
    `dropped` by the kind of error (shown in the heartbeat) and logged once per kind. In lockstep a failed
    step ends the node, after a `failed: <why>` heartbeat that lets the simulator name it and say why.
    """

    name = "node"

    def __init__(self, bus: Bus, config: NodeConfig) -> None:
        self.bus, self.config = bus, config
        self.ack_pub = bus.publisher(f"ack/{self.name}")
        self.beat = Beat(bus, self.name)
        self.trial = -1
        self.errors = 0
        self.dropped: Counter[str] = Counter()  # free-running: messages dropped, by kind of error
        self.status = "alive"  # the heartbeat's text (set by this node's thread, read by the heartbeat's)
        self.t = 0.0  # time of the newest message handled [s]
        self._stop = threading.Event()
        # free-running inputs (observations, predictions) carry no trial number: the newest TrialInfo
        # says which ball is in play (a real rig without one stays in trial 0)
        self.trial_info: TrialInfo | None = None
        self._trial_infos: Latest[TrialInfo] | None = bus.latest("trial", TrialInfo) if config.free else None

    def upstream(self) -> Queue[Any] | Latest[Any]:
        raise NotImplementedError

    def new_trial(self, trial: int) -> None:
        """Forget the previous trial's state."""

    def step(self, upstream: Any) -> bool:
        raise NotImplementedError

    def ready(self) -> None:
        """Announce the node (its subscriptions are declared)."""
        self.beat.put("ready")

    def wait(self, q: Queue[Any], what: str) -> Any:
        """The next message of `q` (lockstep), waiting up to `config.timeout_s`; `NodeStopped` as soon as
        the node is asked to stop."""
        end = time.monotonic() + self.config.timeout_s
        while not self._stop.is_set():
            msg = q.get(timeout=min(WAIT_SLICE_S, max(0.0, end - time.monotonic())))
            if msg is not None:
                return msg
            if time.monotonic() >= end:
                raise TransportError(
                    f"{self.name}: no {what} within {self.config.timeout_s} s (lockstep broken)"
                )
        raise NodeStopped(f"{self.name}: stopped while waiting for {what}")

    def take(self, q: Queue[T], is_for: Callable[[T], bool], what: str) -> T | None:
        """The message of `q` for the frame being handled (`is_for(msg)`), skipping those of earlier
        frames whose hand-over was lost. Under the `loss` fault its publisher's bus may have lost it:
        the draws are the same on every bus (`LossModel`), so this node knows, without waiting, whether
        it was lost (None) or will come (waited for like any lockstep input, however late it is). No
        wall-clock grace decides it, so a loaded machine plays the same trials as a quiet one."""
        if q.lossy and self.bus.lost(q.key):  # the bus's frame: this one's (`handle`)
            return None  # counted where it was lost, by the publisher's bus (`lost_by_fault`)
        while not is_for(msg := self.wait(q, what)):
            if self.bus.loss is None:
                self._out_of_step(msg, what)
        return msg

    def _out_of_step(self, msg: Any, what: str) -> NoReturn:
        raise TransportError(f"{self.name}: {type(msg).__name__} of t = {msg.t:.4f} s arrived for {what}")

    def handle(self, up: Any) -> None:
        trial = getattr(up, "trial", None)
        if trial is None:
            if self._trial_infos is not None:
                self.trial_info = self._trial_infos.latest() or self.trial_info
            trial = self.trial_info.trial if self.trial_info is not None else 0
        if trial != self.trial:
            self.trial = trial
            self.new_trial(trial)
        self.t = up.t
        self.bus.frame = (trial, up.seq)  # what the bus's message loss (the `loss` fault) draws from
        has_data = self.step(up)
        self.ack_pub.put(Ack(t=up.t, seq=up.seq, trial=trial, node=self.name, has_data=has_data))

    def run(self, stop: threading.Event) -> None:
        """Serve until `stop` is set, heartbeating from a thread of its own."""
        self._stop = stop
        q = self.upstream()
        self.ready()
        self.beat.start(lambda: (self.status, self.t))
        try:
            while not stop.is_set():
                up = q.get(timeout=WAIT_SLICE_S)
                if up is None:
                    continue
                try:
                    self.handle(up)
                except NodeStopped:
                    return
                except Exception as exc:
                    if stop.is_set():  # stopped while handling it (its session may be closing): not a failure
                        return
                    if self.config.free:
                        self._drop(up, exc)
                        continue
                    self.errors += 1
                    why = f"frame {up.seq} of trial {self.trial}: {exc!r}"
                    log.exception("%s: failed on %s", self.name, why)
                    self.beat.put(f"{FAILED}{why}"[:500], self.t)
                    raise
        finally:
            self.beat.stop()

    def _drop(self, up: Any, exc: Exception) -> None:
        """Count a message this free-running node could not handle; log the first of each kind."""
        kind = type(exc).__name__
        self.dropped[kind] += 1
        if self.dropped[kind] == 1:
            log.warning(
                "%s: dropped a %s (frame %s): %s: %s (further %s are counted in the heartbeat, not logged)",
                self.name,
                type(up).__name__,
                getattr(up, "seq", "?"),
                kind,
                exc,
                kind,
            )
        kinds = ", ".join(f"{k} {n}" for k, n in sorted(self.dropped.items()))
        self.status = f"alive; dropped {self.dropped.total()}: {kinds}"
