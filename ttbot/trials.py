"""Closed-loop hit trials: the simulator and the nodes over Zenoh, statistics of the outcomes.

`run_trials(config)` plays `n` incoming balls. Each worker process (`ttbot.workers`) opens its
own Zenoh session(s), builds its own MuJoCo world and nodes (`ttbot.nodes.group`), and plays a
contiguous share of the trials; trial i's randomness comes from
`SeedSequence([seed, i])` alone, so the statistics (`ttbot.trial_stats`) are the same for any
number of workers and whether the nodes are threads or OS processes.
"""

from __future__ import annotations

import json
import logging
import signal
import sys
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from sim.ball import Ball
from sim.ballfile import read_balls
from sim.camera_modes import MODES as CAMERA_MODES
from sim.faults import Faults
from sim.launcher import launch
from ttbot.config import check
from ttbot.errors import TransportError
from ttbot.nodes.config import NodeConfig, NodeSettings, one_of
from ttbot.nodes.group import NodeGroup
from ttbot.nodes.names import NODE_NAMES
from ttbot.nodes.sim_node import SimNode, TrialRecord
from ttbot.transport import Bus, free_loopback_port, merge_summaries, open_session
from ttbot.trial_stats import summarize
from ttbot.workers import exit_on_sigterm, play_chunks

if TYPE_CHECKING:
    from sim.trial import TrialWorld
    from ttbot.recording.recorder import Recorder

log = logging.getLogger("ttbot.trials")

# The bundled rig trials play with when none is named: the robot's pair and its mirror image over the
# opponent's half, so that the ball is seen from the opponent's racket on (a serve from the server's
# racket, an elite shot 0.15 s before the net). `perception/rigs/default.yaml`, the robot's pair alone,
# is what `ttbot run perception` and the perception commands default to.
TRIALS_RIG = "full_table"


@dataclass(frozen=True, kw_only=True)
class TrialsConfig(NodeSettings):
    """The options of `ttbot trials` (see its --help): the settings its nodes share (`NodeSettings`:
    prefix, rig, robot, predictor, target, timeout_s) and the trials' own. A `rig` of "" is the bundled
    `TRIALS_RIG` (`rig_file`), for the world and its nodes alike."""

    timeout_s: float = 60.0  # a trial's default: longer than a lone node's (`NodeSettings.timeout_s`)
    n: int = 100
    seed: int = 0
    distribution: str = "amateur"
    balls: str = ""
    camera_mode: str = "drawn"
    workers: int = 1
    processes: bool = False
    zenoh_config: str = ""
    perception_latency_s: float = 0.010
    actuation_latency_s: float = 0.005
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
        check(
            not (self.faults.restart and (self.realtime or self.processes)),
            self,
            "faults",
            "restart with node threads in lockstep only (not simulated yet with --realtime or --processes)",
            self.faults.as_dict(),
        )
        check(self.workers >= 1, self, "workers", "at least 1", self.workers)
        check(self.image_every >= 1, self, "image_every", "at least 1", self.image_every)
        mode = self.camera_mode
        check(mode in CAMERA_MODES, self, "camera_mode", one_of(CAMERA_MODES), mode)
        super().__post_init__()  # the predictor, the target

    def rig_file(self) -> str:
        """The rig file the trials' world and perception node load: `rig`, or the bundled `TRIALS_RIG`."""
        from perception.rig import bundled_rig_path

        return self.rig or str(bundled_rig_path(TRIALS_RIG))

    def node_config(self, prefix: str) -> NodeConfig:
        """The config of the nodes these trials start under `prefix` (a worker's own): the settings they
        share, the whole trigger-to-action latency to plan for, and free-running in real time."""
        return NodeConfig(
            **{**self.node_settings(), "prefix": prefix, "rig": self.rig_file()},
            latency_s=self.perception_latency_s + self.actuation_latency_s,
            free=self.realtime,
            loss=self.faults.loss,
            loss_seed=self.seed,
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


class IncompleteTrials(TransportError):
    """A run ended early (a node died or failed): why, and what it had finished (`run_chunk`'s records,
    message counts and play time)."""

    def __init__(
        self, reason: str, records: list[TrialRecord], messages: dict[str, dict[str, int]], play_s: float
    ) -> None:
        super().__init__(reason)
        self.records, self.messages, self.play_s = records, messages, play_s


def _trial_world(config: TrialsConfig) -> TrialWorld:
    """The MuJoCo world of `config`'s trials: its robot, rig and camera mode, the latency model (in real
    time the nodes' own compute and transport are the perception latency; the arm's stays), the ball's
    spread and the faults."""
    import perception.rig
    import robots
    from sim.trial import LatencyModel, TrialConfig, TrialWorld

    perception_s = 0.0 if config.realtime else config.perception_latency_s
    latency = LatencyModel(perception_s=perception_s, actuation_s=config.actuation_latency_s)
    return TrialWorld(
        robots.load(config.robot),
        perception.rig.load_rig(config.rig_file()),
        config.camera_mode,
        TrialConfig(latency=latency, ball_spread=config.ball_spread, faults=config.faults),
    )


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
    prefix = config.prefix if config.workers == 1 else f"{config.prefix}/w{worker}"
    port = None if config.zenoh_config else free_loopback_port()
    session = open_session(config.zenoh_config or None, listen=[f"tcp/127.0.0.1:{port}"])
    recorder = None
    try:
        bus = Bus(session, prefix=prefix, loss=config.node_config(prefix).loss_model())
        if config.record or config.live:  # its own session, on the bus before the nodes
            recorder = trials_recorder(config, prefix, port, worker)
        world = _trial_world(config)
        sim = SimNode(bus, world, timeout_s=config.timeout_s, realtime=config.realtime)
        try:
            nodes = NodeGroup(  # stops what it started if it fails
                config.node_config(prefix), port, processes=config.processes, zenoh_config=config.zenoh_config
            )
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


def trials_recorder(config: TrialsConfig, prefix: str, port: int | None, worker: int) -> Recorder:
    """The recorder of one `run_chunk` worker (`ttbot trials --record DIR` / `--live`): every key under the
    worker's `prefix`, into `DIR/trials-w<worker>.mcap`, served live on `live_port + worker`; it connects
    to the simulator's session on loopback `port` (or opens from the trials' Zenoh config)."""
    from ttbot.recording.recorder import Recorder, RecorderConfig  # foxglove, mcap: only when recording

    rc = RecorderConfig(
        keys=f"{prefix}/**",
        out=str(Path(config.record) / f"trials-w{worker}.mcap") if config.record else "",
        live=config.live,
        live_port=config.live_port + worker if config.live_port else 0,
        robot=config.robot,
        image_every=config.image_every,
        raw_images=config.record_images,
    )
    node_config: NodeConfig = config.node_config(prefix)
    metadata = {
        "worker": str(worker),
        "trials_config": json.dumps(asdict(config)),
        "node_config": json.dumps(asdict(node_config)),
    }
    connect = [f"tcp/127.0.0.1:{port}"] if port is not None else []
    return Recorder(rc, zenoh_config=config.zenoh_config or None, connect=connect, metadata=metadata)


def _play(
    sim: SimNode,
    nodes: NodeGroup,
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
    if config.faults.restart:
        sim.restart_node = nodes.restart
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
        signal.signal(signal.SIGTERM, exit_on_sigterm)
    chunks = [list(c) for c in np.array_split(np.arange(n), workers) if len(c)]
    bar = tqdm(total=n, desc="trials", unit="trial", file=sys.stderr, disable=not progress)
    t0 = time.perf_counter()
    try:
        jobs = [(config, c, balls, k) for k, c in enumerate(chunks)]
        results = play_chunks(_play_chunk, jobs, n, bar)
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
