"""Where a campaign's chunks run: worker processes of this machine, or Ray tasks.

A chunk is one call of `ttbot.trials.run_chunk` (its own Zenoh sessions, MuJoCo world and nodes) on
some of one cell's trials, under its own key prefix, so that chunks sharing a machine or a Zenoh
network never cross-talk. Each finished trial is sent to the driver the moment it finishes (a
queue: multiprocessing's, or Ray's, an actor), and the chunk's records come back with its result
too, so that nothing depends on which of the two reaches the driver first.
"""

from __future__ import annotations

import logging
import os
import queue
import signal
import sys
from collections.abc import Callable
from typing import Any, Protocol

from sim.ball import Ball
from ttbot.campaign.store import record_to_dict
from ttbot.errors import ConfigError, TTBotError
from ttbot.nodes.sim_node import TrialRecord
from ttbot.trials import TrialsConfig, run_chunk


class _Forward:
    """`run_chunk`'s progress: sends each trial to the driver as (cell id, record dict) as it finishes."""

    def __init__(self, sink: Any, cell_id: str) -> None:
        self.sink, self.cell_id = sink, cell_id

    def put(self, record: TrialRecord) -> None:
        self.sink.put((self.cell_id, record_to_dict(record)))


def play_chunk(
    config: TrialsConfig, cell_id: str, indices: list[int], balls: list[Ball], sink: Any = None
) -> dict[str, Any]:
    """Play a chunk of one cell's trials with `run_chunk` (under `config.prefix`, the chunk's own).

    Each finished trial goes to `sink` (a local worker's: the queue it was started with) the moment
    it finishes; the chunk's records come back with its time [s] and message counts too, so that
    nothing depends on the order in which the two reach the driver.
    """
    sink = sink if sink is not None else _SINK
    records, messages, play_s = run_chunk(config, indices, balls, 0, _Forward(sink, cell_id))
    return {
        "cell": cell_id,
        "prefix": config.prefix,
        "records": [record_to_dict(r) for r in records],
        "play_s": play_s,
        "messages": messages,
    }


class Executor(Protocol):
    """Runs `play_chunk` calls somewhere and hands back what they send."""

    name: str
    parallelism: int  # chunks it runs at once [-]

    @property
    def pending(self) -> int:
        """Chunks submitted and not yet handed back [-]."""
        ...

    def submit(self, *args: Any) -> None: ...

    def wait(self, timeout: float) -> tuple[list[tuple[str, dict[str, Any]]], list[dict[str, Any]]]:
        """The trials sent and the chunks finished since the last call, waiting up to `timeout` [s]."""
        ...

    def close(self, abort: bool) -> None: ...


_SINK: Any = None  # a local worker's queue to the driver (`_init_worker`)


def _init_worker(sink: Any) -> None:
    """A local worker keeps the driver's queue. Ctrl-C is the driver's: on it, or on any failure, the
    driver stops its workers with SIGTERM, which unwinds a chunk so that its nodes and sessions close."""
    global _SINK
    _SINK = sink
    sink.cancel_join_thread()  # exit without waiting for the driver to read: every record comes back twice
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, exit_on_sigterm)


def exit_on_sigterm(signum: int, frame: Any) -> None:
    """SIGTERM unwinds like Ctrl-C (as `SystemExit`), so that `finally` blocks stop workers and close
    nodes and sessions instead of leaving them orphaned."""
    raise SystemExit(128 + signum)


class LocalExecutor:
    """Chunks on worker processes of this machine, spawned as `ttbot trials --workers` spawns them."""

    name = "local"

    def __init__(self, workers: int) -> None:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        ctx = mp.get_context("spawn")
        self.queue: Any = ctx.Queue()
        self.pool = ProcessPoolExecutor(workers, ctx, initializer=_init_worker, initargs=(self.queue,))
        self.parallelism = workers
        self.futures: list[Any] = []

    @property
    def pending(self) -> int:
        return len(self.futures)

    def submit(self, *args: Any) -> None:
        self.futures.append(self.pool.submit(play_chunk, *args))

    def wait(self, timeout: float) -> tuple[list[tuple[str, dict[str, Any]]], list[dict[str, Any]]]:
        from concurrent.futures.process import BrokenProcessPool

        trials = _drain(lambda t: self.queue.get(timeout=t), timeout)
        done = [f for f in self.futures if f.done()]
        self.futures = [f for f in self.futures if f not in done]
        try:
            return trials, [f.result() for f in done]
        except BrokenProcessPool as exc:
            raise TTBotError(f"a local worker process died ({exc})") from exc

    def close(self, abort: bool) -> None:
        import multiprocessing as mp

        if abort:
            for child in mp.active_children():  # this process's multiprocessing children: the workers
                child.terminate()
        self.pool.shutdown(wait=True, cancel_futures=True)


class RayExecutor:
    """Chunks as Ray tasks, one CPU each: on a Ray instance started in this process when `address` is
    empty (its servers on 127.0.0.1 only, no dashboard, `workers` CPUs), on the cluster at `address`
    otherwise (HOST:PORT, or "auto" on one of its nodes); where this process is connected to Ray
    already (`ray.init` done), on that one, left running. Ray retries a chunk whose worker died; the
    driver keeps each trial once."""

    name = "ray"

    def __init__(self, address: str, workers: int) -> None:
        if not address:
            _keep_ray_on_loopback()
        try:
            import ray
            from ray.util.queue import Queue
        except ImportError as exc:
            raise ConfigError("--executor ray needs Ray: pip install 'ttbot[campaign]'") from exc
        self.ray = ray
        self.owned = not ray.is_initialized()
        if self.owned:
            self._connect(address, workers)
        self.queue = Queue(actor_options={"num_cpus": 0})
        self.task = ray.remote(num_cpus=1)(play_chunk)
        self.parallelism = max(1, int(ray.cluster_resources().get("CPU", 1)))
        self.refs: list[Any] = []

    def _connect(self, address: str, workers: int) -> None:
        try:
            if address:
                self.ray.init(address=address, logging_level=logging.WARNING)
            else:
                self.ray.init(
                    num_cpus=workers,
                    include_dashboard=False,
                    _node_ip_address="127.0.0.1",
                    logging_level=logging.WARNING,
                )
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise TTBotError(f"cannot start Ray{f' at {address}' if address else ''}: {exc}") from exc

    @property
    def pending(self) -> int:
        return len(self.refs)

    def submit(self, *args: Any) -> None:
        self.refs.append(self.task.remote(*args, self.queue))

    def wait(self, timeout: float) -> tuple[list[tuple[str, dict[str, Any]]], list[dict[str, Any]]]:
        from ray.exceptions import RayError, RayTaskError

        trials = self.queue.get_nowait_batch(self.queue.qsize())  # one call to the queue's actor
        if not trials:
            trials = _drain(lambda t: self.queue.get(timeout=t), timeout)
        if not self.refs:
            return trials, []
        done, self.refs = self.ray.wait(self.refs, num_returns=len(self.refs), timeout=0)
        try:
            return trials, self.ray.get(done)
        except RayTaskError as exc:
            if isinstance(exc.cause, TTBotError):
                raise exc.cause from None
            raise TTBotError(f"a chunk failed on Ray: {exc.cause!r}") from None
        except RayError as exc:
            raise TTBotError(f"a chunk was lost on Ray: {type(exc).__name__}") from exc

    def close(self, abort: bool) -> None:
        if abort:
            for ref in self.refs:
                self.ray.cancel(ref, force=True)
        if self.owned:
            self.ray.shutdown()
        else:
            self.queue.shutdown()


LOCAL_RAY_ENV = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"


def _keep_ray_on_loopback() -> None:
    """Make a Ray instance started in this process serve on 127.0.0.1 alone.

    Ray 2.61 turns `_node_ip_address="127.0.0.1"` into the machine's reachable address, and its
    servers (GCS, raylet, workers, the driver) then listen on every interface; it keeps them on
    loopback only where clusters are off, as on macOS and Windows, which $RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER
    = 0 says on any system. Ray reads the variable once, when it is imported.
    """
    if "ray" in sys.modules and os.environ.get(LOCAL_RAY_ENV) != "0":
        raise TTBotError(
            f"Ray was imported before ttbot could keep it on loopback: set {LOCAL_RAY_ENV}=0 before "
            "importing it, or give --address"
        )
    os.environ[LOCAL_RAY_ENV] = "0"


def _drain(get: Callable[[float], Any], timeout: float) -> list[Any]:
    """Everything a queue holds: the first item waited for up to `timeout` [s], then what came with it.
    (Ray's queue raises a subclass of `queue.Empty`.)"""
    items = []
    try:
        items.append(get(timeout))
        while True:
            items.append(get(0.001))
    except queue.Empty:
        return items
