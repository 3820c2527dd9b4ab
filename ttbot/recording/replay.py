"""Replay: a recording's Zenoh messages put back on their keys, with their recorded timing.

A node can then run against recorded traffic: `ttbot run planner` against a
replayed trial's predictions, arm states, trial starts and the predictor's
acks plans what the recorded planner planned. Replay everything except what
the node under test publishes itself (`exclude`, Zenoh key expressions), or
it would hear its recorded twin. The payloads are the recorded bytes, as
they crossed Zenoh; only the raw channels (message encoding `ttbot`) are
replayed, each on the key its metadata names.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import zenoh
from mcap.exceptions import McapError
from mcap.reader import make_reader

import ttbot.recording.format as fmt
from ttbot.errors import ConfigError, InputError, TransportError
from ttbot.messages import Heartbeat
from ttbot.transport import Bus


def replay(
    path: str | Path,
    session: zenoh.Session,
    *,
    speed: float = 1.0,
    exclude: Iterable[str] = (),
) -> Counter[str]:
    """Put the raw messages of the recording at `path` on their keys through `session`, in log-time order,
    the recorded gaps between them divided by `speed` (`math.inf`: no gaps), skipping the keys that
    intersect a key expression of `exclude`. Returns the messages put per key."""
    if not speed > 0:
        raise ConfigError(f"replay speed {speed!r}: must be > 0 (inf: as fast as possible)")
    try:
        patterns = [zenoh.KeyExpr(e) for e in exclude]
    except zenoh.ZError as exc:
        raise ConfigError(f"--exclude: not a key expression: {exc}") from exc
    put: Counter[str] = Counter()
    publishers: dict[str, Any] = {}
    try:
        with open(path, "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            if summary is None:
                raise InputError(f"{path}: an MCAP file without a summary (was it closed?)")
            keys = {cid: _replayed_key(c, patterns) for cid, c in summary.channels.items()}
            for replayed in {k for k in keys.values() if k is not None}:
                # declared before the first put, and blocking rather than dropping when the link is
                # congested: a replay keeps every message
                publishers[replayed] = session.declare_publisher(
                    replayed, congestion_control=zenoh.CongestionControl.BLOCK
                )
            first_ns: int | None = None
            start = time.perf_counter()
            for _, channel, message in reader.iter_messages(log_time_order=True):
                key = keys[channel.id]
                if key is None:
                    continue
                if first_ns is None:
                    first_ns = message.log_time
                if math.isfinite(speed):
                    wait = start + (message.log_time - first_ns) / 1e9 / speed - time.perf_counter()
                    if wait > 0:
                        time.sleep(wait)
                publishers[key].put(message.data)
                put[key] += 1
    except (OSError, McapError) as exc:
        raise InputError(f"{path}: not a readable MCAP recording: {exc}") from exc
    finally:
        for pub in publishers.values():
            pub.undeclare()
    return put


def _replayed_key(channel: Any, exclude: list[zenoh.KeyExpr]) -> str | None:
    """The Zenoh key of a raw channel, or None for a channel that is not replayed."""
    if channel.message_encoding != fmt.TTBOT_ENCODING:
        return None
    key = channel.metadata.get(fmt.KEY_METADATA, "")
    if not key:
        raise InputError(f"raw channel {channel.topic!r} names no Zenoh key ({fmt.KEY_METADATA!r} metadata)")
    return None if any(zenoh.KeyExpr(key).intersects(e) for e in exclude) else key


def wait_for_nodes(session: zenoh.Session, prefix: str, nodes: Iterable[str], timeout_s: float) -> None:
    """Wait until each named node has announced itself ready on `<prefix>/heartbeat` (before a replay,
    so that the node under test hears it from the first message)."""
    waiting = set(nodes)
    if not waiting:
        return
    bus = Bus(session, prefix=prefix)
    heartbeats = bus.queue("heartbeat", Heartbeat)
    end = time.monotonic() + timeout_s
    try:
        while waiting:
            hb = heartbeats.get(timeout=max(0.0, end - time.monotonic()))
            if hb is None:
                raise TransportError(f"nodes {sorted(waiting)} did not say ready within {timeout_s} s")
            if hb.status == "ready":
                waiting.discard(hb.node)
    finally:
        heartbeats.undeclare()
    time.sleep(0.2)  # the node's subscriptions reach this session's publishers (as SimNode.wait_ready)
