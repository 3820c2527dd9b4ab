"""What every node shares: its configuration, the lockstep loop, readiness, heartbeats and shutdown."""

from __future__ import annotations

import json
import logging
import threading
import time
from collections import Counter
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from ttbot.errors import ConfigError, TransportError, TTBotError
from ttbot.messages import Ack, TrialInfo
from ttbot.nodes.liveness import FAILED, WAIT_SLICE_S, Beat
from ttbot.transport import Bus, Latest, Queue

log = logging.getLogger("ttbot.nodes")

NODE_NAMES = ("perception", "predictor", "planner")


@dataclass(frozen=True, kw_only=True)
class NodeConfig:
    """Settings every node reads (handed as JSON to nodes in other processes, `ttbot run --node-config`).

    Attributes:
        prefix: key-expression prefix.
        rig: rig file ("" = the bundled default).
        robot: robot name.
        predictor: "physics", "lstm" or "hybrid".
        target: default landing target (x, y) on the opponent's half [m].
        latency_s: trigger-to-action latency the planner plans for [s].
        timeout_s: the longest wait for an upstream message in lockstep [s] (wall time).
        free: free-running (real cameras, a real arm): no lockstep; perception takes the newest frames,
            the planner the newest prediction and arm state, and nothing waits for anything.
    """

    prefix: str = "tt"
    rig: str = ""
    robot: str = "kr6"
    predictor: str = "hybrid"
    target: tuple[float, float] = (0.9, 0.0)
    latency_s: float = 0.015
    timeout_s: float = 30.0
    free: bool = False

    def to_json(self) -> str:
        return json.dumps(asdict(self))

    @classmethod
    def from_json(cls, text: str, source: str) -> NodeConfig:
        """The config in JSON `text`; `ConfigError` naming `source` (a file, "stdin") if it is not one."""
        try:
            data = json.loads(text)
            data["target"] = tuple(data["target"])
            return cls(**data)
        except (ValueError, TypeError, KeyError) as exc:
            raise ConfigError(f"{source}: not a node config: {exc}") from exc

    @classmethod
    def from_file(cls, path: str | Path) -> NodeConfig:
        try:
            text = Path(path).read_text()
        except OSError as exc:
            raise ConfigError(f"{path}: not a node config: {exc}") from exc
        return cls.from_json(text, str(path))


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
