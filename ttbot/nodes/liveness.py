"""Liveness: the nodes' heartbeats, sent and watched, so that a dead or failed node ends a run within seconds.

Every node publishes a `Heartbeat` every `HEARTBEAT_PERIOD_S` from a thread of its own (`Beat`, started by
`LockstepNode.run`), whatever its main loop is doing. Its status text says how it is:

* `ready`: its subscriptions are declared (once, at start);
* `alive`, or `alive; dropped 3: DecodeError 2, IndexError 1`: serving; a free-running node drops a message
  it cannot handle and counts it by the kind of error (`LockstepNode.dropped`);
* `failed: <why>`: a lockstep step raised; the node stops (the lockstep cannot go on without its answer);
* `counts {...}`: its message counts, once, as a node process shuts down (`ttbot run`).

The simulator's side (`Liveness`) reads them between the short slices of its waits: a node whose heartbeat
says it failed, or that has been silent for `DEAD_AFTER_S`, ends the run with a `NodeFailure` that names it,
instead of a lockstep timeout that blames whichever node came next.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Iterable

from ttbot.errors import TransportError
from ttbot.messages import Heartbeat
from ttbot.transport import Bus, Queue

log = logging.getLogger("ttbot.nodes")

HEARTBEAT_PERIOD_S = 0.2  # a node's heartbeat period [s] (wall time)
DEAD_AFTER_S = 2.0  # a node silent this long is dead [s] (wall time): ten heartbeats missed
WAIT_SLICE_S = 0.1  # the simulator's waits poll in slices this long, checking liveness between them [s]
FAILED = "failed: "


class NodeFailure(TransportError):
    """A node died or failed during a run; `node` names it, the message says how."""

    def __init__(self, node: str, reason: str) -> None:
        super().__init__(f"{node}: {reason}")
        self.node = node


class Beat:
    """A node's heartbeat: `put` sends one now; `start` sends `status()` every `HEARTBEAT_PERIOD_S`
    from a thread until `stop`."""

    def __init__(self, bus: Bus, node: str) -> None:
        self.node = node
        self._pub = bus.publisher("heartbeat")
        self._lock = threading.Lock()  # the node's thread and the heartbeat thread both send
        self._seq = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def put(self, status: str, t: float = 0.0) -> None:
        """Send one heartbeat with `status` at time `t` [s] (the node's newest message time)."""
        with self._lock:
            self._seq += 1
            self._pub.put(Heartbeat(t=t, node=self.node, seq=self._seq, status=status))

    def start(self, status: Callable[[], tuple[str, float]]) -> None:
        """Send `status()` = (text, t) every period from a daemon thread."""
        self._thread = threading.Thread(
            target=self._loop, args=(status,), name=f"ttbot-{self.node}-heartbeat", daemon=True
        )
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2 * HEARTBEAT_PERIOD_S)

    def _loop(self, status: Callable[[], tuple[str, float]]) -> None:
        while not self._stop.wait(HEARTBEAT_PERIOD_S):
            try:
                self.put(*status())
            except Exception as exc:  # the session is closing under the node: silence says the rest
                log.debug("%s: heartbeat stopped: %r", self.node, exc)
                return


class Liveness:
    """The simulator's watch over the nodes' heartbeats (see the module docstring).

    A heartbeat counts as seen when `check` drains it from `heartbeats`; the simulator calls `check` at
    least every `WAIT_SLICE_S` while it waits for a node, so a silent node is named within
    `DEAD_AFTER_S` (plus a slice) of the wait's start. `also` is called first on every check: the owner's
    own test of the nodes (`NodeGroup.check`: a node process that exited, a node thread that raised), which
    knows sooner and says more than silence.
    """

    def __init__(
        self,
        heartbeats: Queue[Heartbeat],
        nodes: Iterable[str],
        also: Callable[[], None] | None = None,
        dead_after_s: float = DEAD_AFTER_S,
    ) -> None:
        self.heartbeats, self.also, self.dead_after_s = heartbeats, also, dead_after_s
        now = time.monotonic()
        self.last_seen = dict.fromkeys(nodes, now)

    def check(self) -> None:
        """Raise `NodeFailure` for a node that said it failed, whose process or thread ended, or that has
        been silent for `dead_after_s`."""
        now = time.monotonic()
        for hb in self.heartbeats.drain():
            if hb.node not in self.last_seen:
                continue
            if hb.status.startswith(FAILED):
                raise NodeFailure(hb.node, hb.status)
            self.last_seen[hb.node] = now
        if self.also is not None:
            self.also()
        for node, seen in self.last_seen.items():
            if now - seen > self.dead_after_s:
                raise NodeFailure(node, f"no heartbeat for {now - seen:.1f} s (dead or hung)")

    def await_restart(self, node: str, timeout_s: float) -> None:
        """Wait for the `ready` of `node`, started again in the place of one stopped (the `restart`
        fault), the other nodes' heartbeats counting as seen meanwhile; `NodeFailure` for a node that
        says it failed, `TransportError` after `timeout_s` [s]."""
        end = time.monotonic() + timeout_s
        while True:
            hb = self.heartbeats.get(timeout=WAIT_SLICE_S)
            if hb is not None and hb.status.startswith(FAILED):
                raise NodeFailure(hb.node, hb.status)
            if hb is not None and hb.node in self.last_seen:
                self.last_seen[hb.node] = time.monotonic()
                if hb.node == node and hb.status == "ready":
                    return
            if time.monotonic() > end:
                raise TransportError(f"the restarted {node} did not start within {timeout_s} s")
