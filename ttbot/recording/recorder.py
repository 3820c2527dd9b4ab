"""The recorder: its own Zenoh session, every sample under a key expression logged through Foxglove.

Zenoh hands each sample to `_on_sample` on one of its threads; that only
stamps the receive time (`time.time_ns`, the file's log time) and queues it,
so a slow disk or the scene's kinematics never hold up the bus. One worker
thread logs the queue in arrival order: the raw bytes on the key's channel,
then the Foxglove view (`SceneWriter`). The simulator's ground truth
(`frame_hook`, `trial_done`) and the project's log records go through the
same queue, so the file is written by one thread in one order.
"""

from __future__ import annotations

import dataclasses
import logging
import queue
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import foxglove

import robots
import ttbot.recording.format as fmt
from ttbot import __version__, messages
from ttbot.config import check
from ttbot.errors import ConfigError, DecodeError, TransportError
from ttbot.messages import FrameSet
from ttbot.recording.scene import SceneWriter
from ttbot.transport import open_session

if TYPE_CHECKING:
    from types import TracebackType

    from sim.trial import TrialWorld
    from ttbot.nodes.sim_node import TrialRecord

LIVE_HOST = "127.0.0.1"  # the Foxglove WebSocket server serves this machine only
SETTLE_MAX_S = 5.0  # closing waits at most this long for the traffic to settle [s]
PROJECT_LOGGERS = ("ttbot", "sim", "perception", "prediction", "planning", "robots")
LOG_LEVELS = {"DEBUG": "debug", "INFO": "info", "WARNING": "warning", "ERROR": "error", "CRITICAL": "fatal"}


@dataclass(frozen=True, kw_only=True)
class RecorderConfig:
    """What a `Recorder` records and where it goes.

    Attributes:
        keys: the Zenoh key expression recorded.
        out: the MCAP file to write ("" = none); an existing file is replaced.
        live: serve the Foxglove channels to the Foxglove app over its WebSocket protocol, on
            127.0.0.1:`live_port` (0 = any free port; the port is printed on stderr).
        robot: the arm whose links `/tf` shows (a `robots` registry name).
        image_every: every Nth camera frame of a trial becomes a `CompressedImage` [-].
        raw_images: keep the camera images in the raw `FrameSet`s, every message exactly as it crossed
            Zenoh (drawn cameras of the default rig: 1.8 MB a frame, some 280 MB a trial). Without, the
            raw `FrameSet`s are recorded with their images left out (times, cameras, pixels kept; the
            channel's metadata says `images: dropped`) and the images are in the `CompressedImage`s.
        settle_s: closing waits until no sample has arrived for this long (at most `SETTLE_MAX_S`), so
            that the last messages in flight are in the file [s]; 0 closes at once.
    """

    keys: str = "tt/**"
    out: str = ""
    live: bool = False
    live_port: int = 8765
    robot: str = "kr6"
    image_every: int = 10
    raw_images: bool = False
    settle_s: float = 0.2

    def __post_init__(self) -> None:
        check(bool(self.out) or self.live, self, "out", "a file name unless live", self.out)
        check(
            0 <= self.live_port <= 65535, self, "live_port", "a TCP port (0 = any free one)", self.live_port
        )
        check(self.image_every >= 1, self, "image_every", "at least 1", self.image_every)
        check(self.settle_s >= 0, self, "settle_s", ">= 0 [s]", self.settle_s)


class Recorder:
    """Records a Zenoh network into an MCAP file and/or serves it live to Foxglove (module docstring).

    Attributes:
        counts: samples recorded per Zenoh key (those that did not decode included).
        port: the live server's port (None without `live`).
    """

    def __init__(
        self,
        config: RecorderConfig,
        *,
        zenoh_config: str | None = None,
        connect: Iterable[str] = (),
        metadata: dict[str, str] | None = None,
    ) -> None:
        self.config = config
        self.counts: Counter[str] = Counter()
        self.port: int | None = None
        self.context = foxglove.Context()
        self._raw: dict[tuple[str, type | None], foxglove.Channel] = {}  # per key and class
        self._queue: queue.Queue[tuple[Any, ...] | None] = queue.Queue()
        self._last_arrival = time.monotonic()
        self._error: BaseException | None = None
        self._writer: Any = None
        self._server: Any = None
        self._session: Any = None
        self._subscriber: Any = None  # kept: Zenoh undeclares a dropped subscriber
        self._handler = _LogHandler(self._queue)
        self.scene = SceneWriter(self.context, robots.load(config.robot), config.image_every)
        self._truth_ball = foxglove.Channel(
            fmt.TRUTH_BALL, schema=fmt.BALL_TRUTH_SCHEMA, context=self.context
        )
        self._truth_trial = foxglove.Channel(
            fmt.TRUTH_TRIAL, schema=fmt.TRIAL_TRUTH_SCHEMA, context=self.context
        )
        self._thread = threading.Thread(target=self._work, name="ttbot-recorder", daemon=True)
        try:
            self._open_sinks(metadata or {})
            self._thread.start()
            for name in PROJECT_LOGGERS:
                logging.getLogger(name).addHandler(self._handler)
            self._session = open_session(zenoh_config, connect=connect)
            self._subscriber = self._session.declare_subscriber(config.keys, self._on_sample)
        except BaseException:
            self.close(settle=False)
            raise

    def _open_sinks(self, metadata: dict[str, str]) -> None:
        c = self.config
        if c.out:
            path = Path(c.out)
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                self._writer = foxglove.open_mcap(path, allow_overwrite=True, context=self.context)
            except (OSError, RuntimeError) as exc:  # the SDK raises its file errors as RuntimeError
                raise ConfigError(f"cannot write the recording {path}: {exc}") from exc
            meta = {"ttbot_version": __version__, "keys": c.keys, "robot": c.robot, **metadata}
            self._writer.write_metadata("ttbot", meta)
        if c.live:
            try:
                self._server = foxglove.start_server(
                    name="ttbot",
                    host=LIVE_HOST,
                    port=c.live_port,
                    context=self.context,
                    channel_filter=lambda ch: ch.message_encoding != fmt.TTBOT_ENCODING,
                )
            except RuntimeError as exc:
                raise TransportError(f"cannot serve Foxglove on {LIVE_HOST}:{c.live_port}: {exc}") from exc
            self.port = self._server.port
            print(f"foxglove: live on ws://{LIVE_HOST}:{self.port} ({c.keys})", file=sys.stderr, flush=True)

    # ---------------------------------------------------------------- inputs (any thread)

    def _on_sample(self, sample: Any) -> None:
        self._queue.put(("sample", time.time_ns(), str(sample.key_expr), sample.payload.to_bytes()))
        self._last_arrival = time.monotonic()

    def frame_hook(
        self, trial: int, on_frame: Callable[[TrialWorld], None] | None = None
    ) -> Callable[[TrialWorld], None]:
        """A `SimNode.run_trial` frame callback that records the ball's true state after each camera
        trigger's step of trial `trial` on `/truth/ball` (then calls `on_frame`, if any)."""

        def hook(world: TrialWorld) -> None:
            self._queue.put(("truth", time.time_ns(), int(trial), world.seq, world.ball()))
            if on_frame is not None:
                on_frame(world)

        return hook

    def trial_done(self, record: TrialRecord) -> None:
        """Record a finished trial's outcome, as the simulator saw it, on `/truth/trial`."""
        ball = record.ball
        outcome = {
            "trial": int(record.index),
            "outcome": record.outcome,
            "serve": record.serve,
            "target": list(record.target),
            "ball": {k: [float(v) for v in getattr(ball, k)] for k in ("pos", "vel", "spin")},
            "events": [[t, kind, list(pos)] for t, kind, pos in record.events],
            "hit_time": record.hit_time,
            "landing": list(record.landing) if record.landing is not None else None,
            "planned_hit": list(record.planned_hit) if record.planned_hit is not None else None,
            "frames": record.frames,
            "commands": record.commands,
        }
        self._queue.put(("trial", time.time_ns(), outcome))

    # ---------------------------------------------------------------- the worker

    def _work(self) -> None:
        while (item := self._queue.get()) is not None:
            if self._error is not None:
                continue  # failed: drain, so that close() returns and raises
            try:
                self._handle(*item)
            except Exception as exc:
                self._error = exc

    def _handle(self, kind: str, log_time: int, *data: Any) -> None:
        if kind == "sample":
            key, payload = data
            self._sample(key, payload, log_time)
        elif kind == "truth":
            trial, seq, ball = data
            row = {
                "trial": trial,
                "seq": seq,
                "t": ball.t,
                **{k: getattr(ball, k).tolist() for k in ("pos", "vel", "spin")},
            }
            self._truth_ball.log(row, log_time=log_time)
            self.scene.truth(ball, log_time)
        elif kind == "trial":
            self._truth_trial.log(data[0], log_time=log_time)
        elif kind == "log":
            (rec,) = data
            level = LOG_LEVELS.get(rec.levelname, "unknown")
            self.scene.log_line(log_time, level, rec.getMessage(), rec.name, rec.pathname, rec.lineno)

    def _sample(self, key: str, payload: bytes, log_time: int) -> None:
        self.counts[key] += 1
        try:
            msg = messages.decode(payload)
        except DecodeError:
            self._channel(key, None).log(payload, log_time=log_time)
            return
        if isinstance(msg, FrameSet) and not self.config.raw_images and any(msg.images):
            payload = messages.encode(dataclasses.replace(msg, images=tuple(b"" for _ in msg.images)))
        self._channel(key, type(msg)).log(payload, log_time=log_time)
        self.scene.write(msg, log_time)

    def _channel(self, key: str, cls: type | None) -> foxglove.Channel:
        """The raw channel of `cls` messages on `key` (`cls` None: payloads that did not decode)."""
        channel = self._raw.get((key, cls))
        if channel is None:
            name, data = fmt.ttbot_schema(cls) if cls is not None else (fmt.UNDECODABLE_SCHEMA, b"")
            topic = key if cls is not None else f"ttbot/undecodable/{key}"
            metadata = {fmt.KEY_METADATA: key}
            if cls is FrameSet:
                metadata["images"] = "kept" if self.config.raw_images else "dropped"
            channel = foxglove.Channel(
                topic,
                schema=foxglove.Schema(name=name, encoding=fmt.TTBOT_ENCODING, data=data),
                message_encoding=fmt.TTBOT_ENCODING,
                context=self.context,
                metadata=metadata,
            )
            self._raw[(key, cls)] = channel
        return channel

    # ---------------------------------------------------------------- the end

    def close(self, settle: bool = True) -> None:
        """Wait for the traffic to settle (`RecorderConfig.settle_s`), stop listening, write what is queued,
        finish the file and stop the server. Re-raises what failed in the worker, if anything did."""
        if settle and self._session is not None:
            end = time.monotonic() + SETTLE_MAX_S
            while time.monotonic() < end and time.monotonic() - self._last_arrival < self.config.settle_s:
                time.sleep(0.01)
        if self._session is not None:
            self._session.close()
            self._session = None
        for name in PROJECT_LOGGERS:
            logging.getLogger(name).removeHandler(self._handler)
        if self._thread.is_alive():
            self._queue.put(None)
            self._thread.join()
        if self._writer is not None:
            self._writer.close()
            self._writer = None
        if self._server is not None:
            self._server.stop()
            self._server = None
        if self._error is not None:
            raise self._error

    def __enter__(self) -> Recorder:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


class _LogHandler(logging.Handler):
    """Queues the project's log records for the `/log` channel."""

    def __init__(self, sink: queue.Queue[tuple[Any, ...] | None]) -> None:
        super().__init__()
        self.sink = sink

    def emit(self, record: logging.LogRecord) -> None:
        self.sink.put(("log", time.time_ns(), record))
