"""What every node shares: its configuration, the lockstep loop, readiness and shutdown."""

from __future__ import annotations

import json
import logging
import threading
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from ttbot.errors import ConfigError, TransportError
from ttbot.messages import Ack, Heartbeat, TrialInfo
from ttbot.transport import Bus, Latest, Queue

log = logging.getLogger("ttbot.nodes")

NODE_NAMES = ("perception", "predictor", "planner")


@dataclass(frozen=True, kw_only=True)
class NodeConfig:
    """Settings every node reads (written as JSON for nodes in other processes).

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

    def to_file(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(asdict(self)))

    @classmethod
    def from_file(cls, path: str | Path) -> NodeConfig:
        try:
            data = json.loads(Path(path).read_text())
            data["target"] = tuple(data["target"])
            return cls(**data)
        except (OSError, ValueError, TypeError, KeyError) as exc:
            raise ConfigError(f"{path}: not a node config: {exc}") from exc


class LockstepNode:
    """A node that answers each upstream `Ack` (or `FrameSet`) with its results and its own `Ack`.

    Subclasses set `name`, declare their subscriptions in `__init__` (before `ready()`) and implement
    `step(upstream) -> bool` (True when they published a result for that frame).
    """

    name = "node"

    def __init__(self, bus: Bus, config: NodeConfig) -> None:
        self.bus, self.config = bus, config
        self.ack_pub = bus.publisher(f"ack/{self.name}")
        self.trial = -1
        self.errors = 0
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
        self.bus.publisher("heartbeat").put(Heartbeat(t=0.0, node=self.name, seq=0, status="ready"))

    def wait(self, q: Queue[Any], what: str) -> Any:
        msg = q.get(timeout=self.config.timeout_s)
        if msg is None:
            raise TransportError(f"{self.name}: no {what} within {self.config.timeout_s} s (lockstep broken)")
        return msg

    def handle(self, up: Any) -> None:
        trial = getattr(up, "trial", None)
        if trial is None:
            if self._trial_infos is not None:
                self.trial_info = self._trial_infos.latest() or self.trial_info
            trial = self.trial_info.trial if self.trial_info is not None else 0
        if trial != self.trial:
            self.trial = trial
            self.new_trial(trial)
        has_data = self.step(up)
        self.ack_pub.put(Ack(t=up.t, seq=up.seq, trial=trial, node=self.name, has_data=has_data))

    def run(self, stop: threading.Event) -> None:
        """Serve until `stop` is set."""
        q = self.upstream()
        self.ready()
        while not stop.is_set():
            up = q.get(timeout=0.1)
            if up is None:
                continue
            try:
                self.handle(up)
            except Exception:
                self.errors += 1
                log.exception("%s: failed on frame %s of trial %s", self.name, up.seq, up.trial)
                raise
