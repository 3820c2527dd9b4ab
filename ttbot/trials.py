"""Closed-loop hit trials: the simulator and the nodes over Zenoh, statistics of the outcomes.

`run_trials(config)` plays `n` incoming balls. Each worker process opens its
own Zenoh session(s), builds its own MuJoCo world and nodes, and plays a
contiguous share of the trials; trial i's randomness comes from
`SeedSequence([seed, i])` alone, so the statistics are the same for any
number of workers and whether the nodes are threads or OS processes.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing as mp
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from prediction.table import HALF_LENGTH_M, HALF_WIDTH_M, on_table
from sim import stats
from sim.ball import Ball
from sim.ballfile import read_balls
from sim.faults import Faults
from sim.launcher import launch
from sim.referee import OUTCOMES
from ttbot.config import check
from ttbot.errors import ConfigError, TransportError
from ttbot.messages import Heartbeat
from ttbot.nodes.base import NODE_NAMES, NodeConfig
from ttbot.nodes.liveness import WAIT_SLICE_S, NodeFailure
from ttbot.nodes.sim_node import SimNode, TrialRecord
from ttbot.transport import Bus, free_loopback_port, merge_summaries, open_session

log = logging.getLogger("ttbot.trials")

ON_TARGET_M = 0.2  # a return lands "on target" within this distance of the target [m]
SHUTDOWN_S = 5.0  # the longest wait for node processes to shut down and send their counts [s]
PROCESS_EXIT_S = 1.0  # after that, the longest wait for a terminated node process to exit [s]


@dataclass(frozen=True, kw_only=True)
class TrialsConfig:
    """The options of `ttbot trials` (see its --help)."""

    n: int = 100
    seed: int = 0
    distribution: str = "amateur"
    balls: str = ""
    robot: str = "kr6"
    rig: str = ""
    camera_mode: str = "drawn"
    predictor: str = "hybrid"
    target: tuple[float, float] = (0.9, 0.0)
    workers: int = 1
    processes: bool = False
    zenoh_config: str = ""
    prefix: str = "tt"
    perception_latency_s: float = 0.010
    actuation_latency_s: float = 0.005
    timeout_s: float = 60.0
    ball_spread: bool = False
    realtime: bool = False
    faults: Faults = field(default_factory=Faults)
    record: str = ""  # folder of MCAP recordings, one per worker ("" = none; ttbot.recording)
    live: bool = False  # serve the trials to the Foxglove app, on 127.0.0.1:live_port + worker
    live_port: int = 8765  # 0 = any free port (printed on stderr)
    image_every: int = 10  # recorded / served camera images: every Nth frame [-]
    record_images: bool = False  # also keep every frame's images in the recorded FrameSets (large)

    def __post_init__(self) -> None:
        check(self.n >= 1, self, "n", "at least 1", self.n)
        check(isinstance(self.faults, Faults), self, "faults", "a sim.faults.Faults", self.faults)
        check(
            not (self.realtime and self.faults.delay_ms),
            self,
            "faults",
            "no delay fault with --realtime (the compute's own latency is real there)",
            self.faults.as_dict(),
        )
        check(self.workers >= 1, self, "workers", "at least 1", self.workers)
        check(self.image_every >= 1, self, "image_every", "at least 1", self.image_every)
        check(
            self.camera_mode in ("projected", "drawn", "rendered"),
            self,
            "camera_mode",
            "projected, drawn or rendered",
            self.camera_mode,
        )
        check(
            self.predictor in ("physics", "lstm", "hybrid"),
            self,
            "predictor",
            "physics, lstm or hybrid",
            self.predictor,
        )
        x, y = self.target
        half = f"a point on the opponent's half (0 < x <= {HALF_LENGTH_M}, |y| <= {HALF_WIDTH_M}) [m]"
        check(x > 0 and on_table(x, y), self, "target", half, self.target)

    def node_config(self, prefix: str) -> NodeConfig:
        return NodeConfig(
            prefix=prefix,
            rig=self.rig,
            robot=self.robot,
            predictor=self.predictor,
            target=self.target,
            latency_s=self.perception_latency_s + self.actuation_latency_s,
            timeout_s=self.timeout_s,
            free=self.realtime,
        )


@dataclass
class TrialsResult:
    summary: dict[str, Any]
    records: list[TrialRecord] = field(default_factory=list)


def trial_seed(seed: int, index: int) -> int:
    """Trial `index`'s own seed: independent of how trials are split over workers."""
    return int(np.random.SeedSequence([seed, index]).generate_state(1)[0])


def incoming_balls(config: TrialsConfig) -> list[Ball]:
    if config.balls:
        balls = read_balls(config.balls)
        return balls[: config.n]
    return launch(config.distribution, config.n, config.seed)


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


class IncompleteTrials(TransportError):
    """A run ended early (a node died or failed): why, and what it had finished (`run_chunk`'s records,
    message counts and play time)."""

    def __init__(
        self, reason: str, records: list[TrialRecord], messages: dict[str, dict[str, int]], play_s: float
    ) -> None:
        super().__init__(reason)
        self.records, self.messages, self.play_s = records, messages, play_s


def die_with_parent(parent_pid: int) -> None:
    """Have Linux send this process SIGTERM when its parent, `parent_pid`, ends (prctl PR_SET_PDEATHSIG):
    node processes and trial workers then never outlive the run that started them, whatever signal ended
    it, SIGKILL included. A parent already gone ends this process now. Elsewhere than Linux, a no-op."""
    if sys.platform != "linux":
        return
    import ctypes

    pr_set_pdeathsig = 1
    ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, int(signal.SIGTERM), 0, 0, 0)
    if os.getppid() != parent_pid:  # it ended before the call took effect
        raise SystemExit(128 + signal.SIGTERM)


class _Nodes:
    """The perception, predictor and planner nodes, as threads of this process or as OS processes.

    Every node has its own Zenoh session, as on a robot: a thread opens one in this process, a process
    its own. Each connects to the simulator's session (loopback TCP on `port`; the nodes find one
    another through it, by Zenoh's gossip, and connect directly), or, with
    `config.zenoh_config`, opens from that file like the simulator's (a client configuration of the
    user's router, say), so every message between the simulator and a node crosses a session.

    A node process reads its `NodeConfig` from its stdin (no file to leave behind), dies with this process
    (`ttbot run --parent`: `die_with_parent`) and has a process group of its own, so that a Ctrl-C at the
    terminal reaches this process alone, which stops its nodes.
    """

    def __init__(self, config: TrialsConfig, node_config: NodeConfig, port: int | None) -> None:
        self.config = config
        self.stop = threading.Event()
        self.threads: list[threading.Thread] = []
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.sessions: list[Any] = []
        self.buses: list[Bus] = []
        self._errors: list[tuple[str, BaseException]] = []
        connect = [f"tcp/127.0.0.1:{port}"] if port is not None else []
        try:
            if config.processes:
                self._start_processes(node_config, connect)
            else:
                self._start_threads(node_config, connect)
        except BaseException:
            self.close(None)
            raise

    def _start_processes(self, node_config: NodeConfig, connect: list[str]) -> None:
        where = (
            ["--zenoh-config", self.config.zenoh_config]
            if self.config.zenoh_config
            else ["--connect", *connect]
        )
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
        for name in NODE_NAMES:
            session = open_session(self.config.zenoh_config or None, connect=connect)
            self.sessions.append(session)
            bus = Bus(session, prefix=node_config.prefix)
            self.buses.append(bus)
            node = make_node(name, bus, node_config)
            th = threading.Thread(target=self._run, args=(node,), name=f"ttbot-{name}", daemon=True)
            self.threads.append(th)
            th.start()

    def _run(self, node: Any) -> None:
        try:
            node.run(self.stop)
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
        self.stop.set()
        for th in self.threads:
            th.join(timeout=5)
        parts += [bus.summary() for bus in self.buses]
        for session in self.sessions:
            session.close()
        self.sessions = []
        return parts

    def _shut_down_processes(self, sim: SimNode) -> list[dict[str, dict[str, int]]]:
        """Ask the node processes to shut down (a "shutdown" heartbeat) and collect the counts they send."""
        import json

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


def run_chunk(
    config: TrialsConfig,
    indices: list[int],
    balls: list[Ball],
    worker: int,
    progress: Any = None,
    on_frame: Any = None,
) -> tuple[list[TrialRecord], dict[str, dict[str, int]], float]:
    """Play trials `indices` in this process with its own session(s); (records, message counts, seconds).

    A node that dies or fails ends the chunk at once with `IncompleteTrials`, which holds the trials
    finished before it; an interrupt (Ctrl-C, SIGTERM) stops the nodes at once and goes on up."""
    import perception.rig
    import robots
    from sim.trial import LatencyModel, TrialConfig, TrialWorld

    prefix = config.prefix if config.workers == 1 else f"{config.prefix}/w{worker}"
    port = None if config.zenoh_config else free_loopback_port()
    session = open_session(config.zenoh_config or None, listen=[f"tcp/127.0.0.1:{port}"])
    recorder = None
    try:
        bus = Bus(session, prefix=prefix)
        if config.record or config.live:  # its own session, on the bus before the nodes
            from ttbot.recording.recorder import trials_recorder

            recorder = trials_recorder(config, prefix, port, worker)
        # real time: the nodes' own compute and transport are the perception latency; the arm's stays
        perception_s = 0.0 if config.realtime else config.perception_latency_s
        latency = LatencyModel(perception_s=perception_s, actuation_s=config.actuation_latency_s)
        world = TrialWorld(
            robots.load(config.robot),
            perception.rig.load_rig(config.rig or None),
            config.camera_mode,
            TrialConfig(latency=latency, ball_spread=config.ball_spread, faults=config.faults),
        )
        sim = SimNode(bus, world, timeout_s=config.timeout_s, realtime=config.realtime)
        try:
            nodes = _Nodes(config, config.node_config(prefix), port)  # stops what it started if it fails
            records: list[TrialRecord] = []
            try:
                elapsed, failure = _play(
                    sim, nodes, config, indices, balls, records, progress, on_frame, recorder
                )
            except BaseException:  # an interrupt (or a bug): stop the nodes at once
                nodes.close(None)
                raise
            parts = nodes.close(sim)
        finally:
            world.close()
        messages = merge_summaries([bus.summary(), *parts])
        if failure is not None:
            raise IncompleteTrials(str(failure), records, messages, elapsed) from failure
        return records, messages, elapsed
    finally:
        if recorder is not None:
            recorder.close()
        session.close()


def _play(
    sim: SimNode,
    nodes: _Nodes,
    config: TrialsConfig,
    indices: list[int],
    balls: list[Ball],
    records: list[TrialRecord],
    progress: Any,
    on_frame: Any,
    recorder: Any = None,
) -> tuple[float, TransportError | None]:
    """Play trials `indices` into `records`: (seconds playing, once the nodes are up; the transport
    failure, a node's death above all, that ended them early, or None). A `recorder`
    (`ttbot.recording`) gets each frame's truth and each trial's outcome."""
    t0 = time.perf_counter()
    try:
        sim.wait_ready(NODE_NAMES, nodes.check)
        t0 = time.perf_counter()
        for i in indices:
            ball = balls[i]
            target = tuple(ball.target) if ball.target is not None else config.target
            seed = trial_seed(config.seed, i)
            if config.realtime:
                records.append(sim.run_trial_realtime(i + 1, ball, seed, target))
            else:
                hook = recorder.frame_hook(i + 1, on_frame) if recorder is not None else on_frame
                records.append(sim.run_trial(i + 1, ball, seed, target, hook))
            if recorder is not None:
                recorder.trial_done(records[-1])
            nodes.check()
            if progress is not None:
                progress.put(records[-1])  # each finished trial, as it finishes
    except TransportError as exc:
        log.error("trials: stopping after %d trials: %s", len(records), exc)
        return time.perf_counter() - t0, exc
    return time.perf_counter() - t0, None


def _play_chunk(
    config: TrialsConfig, indices: list[int], balls: list[Ball], worker: int, progress: Any
) -> tuple[list[TrialRecord], dict[str, dict[str, int]], float, str | None]:
    """`run_chunk`, with why it ended early (None if it did not) as a fourth element."""
    try:
        return (*run_chunk(config, indices, balls, worker, progress), None)
    except IncompleteTrials as exc:
        return exc.records, exc.messages, exc.play_s, str(exc)


_progress: Any = None  # a worker process's queue of finished trials (`_init_worker`)


def _init_worker(progress: Any, parent_pid: int) -> None:
    """Set up a worker process: it dies with the parent and unwinds on SIGTERM (the parent's
    `Pool.terminate`), so that its nodes are stopped too. It ignores Ctrl-C from its start
    (`_sigint_ignored`): the parent answers it, by terminating the pool."""
    global _progress
    die_with_parent(parent_pid)
    signal.signal(signal.SIGTERM, _exit_on_sigterm)
    _progress = progress


@contextlib.contextmanager
def _sigint_ignored() -> Iterator[None]:
    """Ignore SIGINT in this (main) thread meanwhile: the processes started then inherit "ignored", which
    Python keeps, so a Ctrl-C even while they import reaches only this process."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _worker(args: tuple[TrialsConfig, list[int], list[Ball], int]) -> Any:
    return _play_chunk(*args, _progress)


def run_trials(config: TrialsConfig, progress: bool = True) -> TrialsResult:
    """Play the trials and compute their statistics. When a node dies or fails, the trials finished before
    it are kept: the summary says `"incomplete": true` and why (`"incomplete_reason"`); its rates are over
    those `n` trials of the `n_planned`."""
    from tqdm import tqdm

    balls = incoming_balls(config)
    n = len(balls)
    workers = min(config.workers, n)
    if threading.current_thread() is threading.main_thread():
        # a SIGTERM unwinds like Ctrl-C, so that worker and node processes are stopped, not orphaned
        signal.signal(signal.SIGTERM, _exit_on_sigterm)
    chunks = [list(c) for c in np.array_split(np.arange(n), workers) if len(c)]
    bar = tqdm(total=n, desc="trials", unit="trial", file=sys.stderr, disable=not progress)
    t0 = time.perf_counter()
    try:
        results = _play_chunks(config, chunks, balls, bar)
    finally:  # an interrupt included: the bar's last line comes before whatever is said next
        bar.close()
    wall = time.perf_counter() - t0
    records = sorted((r for res in results for r in res[0]), key=lambda r: r.index)
    messages = merge_summaries([res[1] for res in results])
    play_s = max(res[2] for res in results)  # the slowest worker's time playing trials, set-up excluded
    summary = summarize(records, messages, play_s, config)
    summary["wall_s"] = wall
    failures = [res[3] for res in results if res[3] is not None]
    summary["n_planned"] = n
    summary["incomplete"] = bool(failures)
    summary["incomplete_reason"] = "; ".join(failures) if failures else None
    return TrialsResult(summary=summary, records=records)


def _play_chunks(config: TrialsConfig, chunks: list[list[int]], balls: list[Ball], bar: Any) -> list[Any]:
    """`_play_chunk` of each chunk: in this process for one, in a pool of worker processes for several."""
    if len(chunks) == 1:
        return [_play_chunk(config, chunks[0], balls, 0, _Ticker(bar))]
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    with _sigint_ignored():
        pool = ctx.Pool(len(chunks), initializer=_init_worker, initargs=(q, os.getpid()))
    with pool:
        pending = pool.map_async(_worker, [(config, c, balls, k) for k, c in enumerate(chunks)])
        done, n = 0, sum(len(c) for c in chunks)
        while done < n and not pending.ready():
            try:
                q.get(timeout=0.5)
                done += 1
                bar.update(1)
            except queue.Empty:
                pass
        return pending.get()


def _exit_on_sigterm(signum: int, frame: Any) -> None:
    raise SystemExit(128 + signum)


class _Ticker:
    def __init__(self, bar: Any) -> None:
        self.bar = bar

    def put(self, record: TrialRecord) -> None:
        self.bar.update(1)


def summarize(
    records: list[TrialRecord], messages: dict[str, Any], play_s: float, config: TrialsConfig
) -> dict[str, Any]:
    """The trials' statistics (the `--json` object). `play_s` [s] is the time spent playing trials (the
    slowest worker's, once its world and nodes are up): `trials_per_s` is the throughput, set-up
    excluded; `wall_s` (added by `run_trials`) includes it."""
    outcomes = Counter(r.outcome for r in records)
    valid = [r for r in records if r.outcome != "invalid_incoming"]
    landing = [r.landing_error_m for r in valid if r.landing_error_m is not None]
    on_target = sum(1 for e in landing if e <= ON_TARGET_M)
    pred_err = [r.prediction_error_at_hit_mm for r in valid if r.prediction_error_at_hit_mm is not None]
    plan_ms = [v for r in records for v in r.plan_ms]
    o2c = [v for r in records for v in r.obs_to_command_ms]
    overall = stats.rates([r.outcome for r in records])
    return {
        **overall,
        "on_target_rate": on_target / len(valid) if valid else None,
        "landing_error_m_median": stats.percentile(landing, 50),
        "outcomes": {k: outcomes.get(k, 0) for k in OUTCOMES},
        **{
            kind: stats.rates([r.outcome for r in records if r.serve == (kind == "serves")])
            for kind in ("serves", "rally")
        },
        "prediction_error_at_hit_mm_median": stats.percentile(pred_err, 50),
        "plan_ms_p50": stats.percentile(plan_ms, 50),
        "plan_ms_p99": stats.percentile(plan_ms, 99),
        "obs_to_command_ms_p50": stats.percentile(o2c, 50),
        "obs_to_command_ms_p99": stats.percentile(o2c, 99),
        "messages": {"per_key": messages, "lost": sum(v.get("lost", 0) for v in messages.values())},
        "safety_rejections": sum(r.rejected for r in records),
        **({"realtime": realtime_summary(records)} if config.realtime else {}),
        **({"faults": faults_summary(records, config)} if config.faults.any else {}),
        "trials_per_s": len(records) / play_s if play_s > 0 else None,
        "seed": config.seed,
        "config": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(config).items()},
    }


def realtime_summary(records: list[TrialRecord]) -> dict[str, Any]:
    """What running at wall-clock pace cost, over the trials (`RealtimeCounts`; times [ms])."""
    rts = [r.realtime for r in records if r.realtime is not None]
    lag = [v for rt in rts for v in rt.world_lag_ms]
    late = [v for rt in rts for v in rt.late_ms]
    frames, steps = sum(r.frames for r in records), sum(rt.steps for rt in rts)
    preds = sum(rt.predictions for rt in rts)
    return {
        "note": "outcomes depend on this machine's timing: not reproducible ball by ball",
        "frames": frames,
        "frames_dropped": sum(rt.frames_dropped for rt in rts),
        "predictions": preds,
        "predictions_superseded": sum(rt.predictions_superseded for rt in rts),
        "commands": sum(r.commands for r in records),
        "late_plans": sum(rt.late_plans for rt in rts),
        "late_ms_p50": stats.percentile(late, 50),
        "world_lag_ms_p50": stats.percentile(lag, 50),
        "world_lag_ms_p99": stats.percentile(lag, 99),
        "world_lag_ms_max": max(lag) if lag else None,
        "steps_behind_share": sum(rt.steps_behind for rt in rts) / steps if steps else None,
    }


def faults_summary(records: list[TrialRecord], config: TrialsConfig) -> dict[str, Any]:
    """The faults injected (`--fault` names and values) and what they did, summed over the trials."""
    injected: Counter[str] = Counter()
    for r in records:
        injected.update(r.faults)
    return {**config.faults.as_dict(), "injected": dict(injected)}
