"""The perception, predictor and planner nodes of a run: each by name (`make_node`), all of them as
threads of this process or as OS processes (`NodeGroup`)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from ttbot.errors import ConfigError
from ttbot.messages import Heartbeat
from ttbot.nodes.config import NodeConfig
from ttbot.nodes.liveness import WAIT_SLICE_S, NodeFailure
from ttbot.nodes.names import NODE_NAMES
from ttbot.transport import Bus, open_session

if TYPE_CHECKING:
    from ttbot.nodes.sim_node import SimNode

SHUTDOWN_S = 5.0  # the longest wait for node processes to shut down and send their counts [s]
PROCESS_EXIT_S = 1.0  # after that, the longest wait for a terminated node process to exit [s]


def make_node(name: str, bus: Bus, config: NodeConfig):  # type: ignore[no-untyped-def]
    """A node by name (imports only what it needs)."""
    if name == "perception":
        from ttbot.nodes.perception_node import PerceptionNode

        return PerceptionNode(bus, config)
    if name == "predictor":
        from ttbot.nodes.predictor_node import PredictorNode

        return PredictorNode(bus, config)
    if name == "planner":
        from ttbot.nodes.planner_node import PlannerNode

        return PlannerNode(bus, config)
    raise ConfigError(f"unknown node {name!r}; nodes: {NODE_NAMES}")


@dataclass
class _NodeThread:
    """A node running as a thread of this process: its session, its bus, its own stop and its thread."""

    session: Any
    bus: Bus
    stop: threading.Event = field(default_factory=threading.Event)
    thread: threading.Thread | None = None


class NodeGroup:
    """The perception, predictor and planner nodes, as threads of this process or as OS processes
    (`processes`).

    Every node has its own Zenoh session, as on a robot: a thread opens one in this process, a process
    its own. Each connects to the simulator's session (loopback TCP on `port`; the nodes find one
    another through it, by Zenoh's gossip, and connect directly), or, with
    `zenoh_config`, opens from that file like the simulator's (a client configuration of the
    user's router, say), so every message between the simulator and a node crosses a session.

    A node process reads its `NodeConfig` from its stdin (no file to leave behind), dies with this process
    (`ttbot run --parent`: `ttbot.workers.die_with_parent`) and has a process group of its own, so that a
    Ctrl-C at the terminal reaches this process alone, which stops its nodes.
    """

    def __init__(
        self, node_config: NodeConfig, port: int | None, *, processes: bool, zenoh_config: str
    ) -> None:
        self.zenoh_config = zenoh_config
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.threads: dict[str, _NodeThread] = {}
        self._errors: list[tuple[str, BaseException]] = []
        connect = [f"tcp/127.0.0.1:{port}"] if port is not None else []
        try:
            if processes:
                self._start_processes(node_config, connect)
            else:
                self._start_threads(node_config, connect)
        except BaseException:
            self.close(None)
            raise

    def _start_processes(self, node_config: NodeConfig, connect: list[str]) -> None:
        where = ["--zenoh-config", self.zenoh_config] if self.zenoh_config else ["--connect", *connect]
        for name in NODE_NAMES:
            cmd = [
                sys.executable,
                "-m",
                "ttbot.cli",
                "run",
                name,
                "--node-config",
                "-",
                "--parent",
                str(os.getpid()),
                *where,
            ]
            proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, process_group=0)
            self.procs[name] = proc
            assert proc.stdin is not None
            try:
                proc.stdin.write(node_config.to_json().encode())
                proc.stdin.close()
            except BrokenPipeError:  # it died at once: check() says how
                pass

    def _start_threads(self, node_config: NodeConfig, connect: list[str]) -> None:
        self._thread_config, self._connect = node_config, connect
        for name in NODE_NAMES:
            self._start_thread(name)

    def _start_thread(self, name: str, replacing: Bus | None = None) -> None:
        """Start node `name` as a thread with a session of its own (in the place of the node whose bus
        was `replacing`: its counts go on)."""
        session = open_session(self.zenoh_config or None, connect=self._connect)
        bus = Bus(session, prefix=self._thread_config.prefix, loss=self._thread_config.loss_model())
        if replacing is not None:
            bus.carry_counts(replacing)
        entry = self.threads[name] = _NodeThread(session, bus)  # closed by `close` if the node fails to start
        node = make_node(name, bus, self._thread_config)
        entry.thread = threading.Thread(
            target=self._run, args=(node, entry.stop), name=f"ttbot-{name}", daemon=True
        )
        entry.thread.start()

    def restart(self, name: str) -> None:
        """Stop node thread `name`, close its session (whatever it knew is gone) and start a new one in
        its place (the `restart` fault); the caller waits for it to announce itself."""
        old = self.threads[name]
        old.stop.set()
        if old.thread is not None:
            old.thread.join(timeout=5)
            if old.thread.is_alive():
                raise NodeFailure(name, "did not stop to be restarted")
        old.session.close()
        self._start_thread(name, replacing=old.bus)

    def _run(self, node: Any, stop: threading.Event) -> None:
        try:
            node.run(stop)
        except BaseException as exc:  # surfaced by check()
            self._errors.append((node.name, exc))

    def check(self) -> None:
        """Raise `NodeFailure` naming a node thread that raised or a node process that ended."""
        if self._errors:
            name, exc = self._errors[0]
            raise NodeFailure(name, f"failed: {exc!r}") from exc
        for name, p in self.procs.items():
            if (code := p.poll()) is not None:
                how = f"was killed by {signal.Signals(-code).name}" if code < 0 else f"exited with {code}"
                raise NodeFailure(name, f"its process {how}")

    def close(self, sim: SimNode | None) -> list[dict[str, dict[str, int]]]:
        """Stop the nodes and close their sessions; the message counts of those that could give them.

        With `sim` (the run is ending as it should, or after a node failure) the node processes still running
        are asked to shut down and send their counts; without (an interrupt, a failed start), they are
        terminated at once."""
        parts = self._shut_down_processes(sim) if sim is not None else []
        for p in self.procs.values():
            if p.poll() is None:
                p.terminate()
        end = time.monotonic() + PROCESS_EXIT_S
        for p in self.procs.values():
            try:
                p.wait(timeout=max(0.0, end - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        for entry in self.threads.values():
            entry.stop.set()
        for entry in self.threads.values():
            if entry.thread is not None:
                entry.thread.join(timeout=5)
        parts += [entry.bus.summary() for entry in self.threads.values()]
        for entry in self.threads.values():
            entry.session.close()
        self.threads = {}
        return parts

    def _shut_down_processes(self, sim: SimNode) -> list[dict[str, dict[str, int]]]:
        """Ask the node processes to shut down (a "shutdown" heartbeat) and collect the counts they send."""
        waiting = {name for name, p in self.procs.items() if p.poll() is None}
        if not waiting:
            return []
        sim.bus.publisher("heartbeat").put(Heartbeat(t=0.0, node="sim", seq=0, status="shutdown"))
        parts, end = [], time.monotonic() + SHUTDOWN_S
        while waiting and time.monotonic() < end:
            hb = sim.heartbeats.get(timeout=WAIT_SLICE_S)
            if hb is None:  # nothing in flight: a process that has exited will send nothing more
                waiting = {name for name in waiting if self.procs[name].poll() is None}
            elif hb.node in waiting and hb.status.startswith("counts "):
                parts.append(json.loads(hb.status[len("counts ") :]))
                waiting.discard(hb.node)
        for p in self.procs.values():
            try:
                p.wait(timeout=max(0.0, end - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
        return parts
