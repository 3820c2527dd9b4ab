"""A small transport layer over Eclipse Zenoh: sessions, key expressions, typed publishers and subscribers.

Default configuration (DESIGN.md "Zenoh"): peer mode, multicast scouting off,
every session listening on loopback only (`tcp/127.0.0.1:<port>`, port 0 = any
free one) and connecting to the loopback endpoints it is given. Zenoh's own
defaults (multicast scouting to 224.0.0.224, listening on every interface) are
therefore never in effect. A deployment passes `--zenoh-config FILE` (a Zenoh
JSON5 file: router mode, TLS, authentication, access control are Zenoh's own
features) and that file is used as it is; one that listens or connects beyond
loopback, or scouts by multicast (Zenoh's default where a file does not turn
it off), gets one warning line on stderr naming what it opens (`load_config`).
`configs/zenoh/` is such a deployment: one router, mutual TLS, access control.

Key expressions live under one prefix (default `tt`): `tt/ball/observation`,
`tt/ball/prediction`, `tt/arm/command`, `tt/arm/state`, `tt/sim/event`, ...

Subscribers come in two kinds: a `Queue` (every sample kept, in order; lockstep
simulation uses it, and its counts prove nothing was lost) and `Latest` (a
Zenoh ring channel of one: a real-time consumer sees only the newest sample,
never a stale backlog).

A bus may lose messages on purpose (`LossModel`, the `loss=P` fault of `ttbot trials`): its publishers
of the keys a real robot sends over a network (`LOSSY`) drop each message with probability P, drawn
from the run's seed, the key and the frame the message belongs to (`Bus.frame`), so the same messages
are lost on every run and in every process, and the simulator can tell which of its own it lost.
"""

from __future__ import annotations

import ipaddress
import json
import queue
import socket
import sys
import threading
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Generic, TypeVar

import zenoh

from ttbot import messages
from ttbot.errors import ConfigError, DecodeError, TransportError
from ttbot.loss import LOSSY, LossModel

T = TypeVar("T")

KEYS = {
    "frames": "camera/frames",
    "observation": "ball/observation",
    "prediction": "ball/prediction",
    "command": "arm/command",
    "state": "arm/state",
    "arm_control": "arm/control",
    "event": "sim/event",
    "heartbeat": "heartbeat",
    "plan": "plan/summary",
    "trial": "sim/trial",
}


def free_loopback_port() -> int:
    """A TCP port on 127.0.0.1 that is free now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def loopback_config(
    listen: Iterable[str] = ("tcp/127.0.0.1:0",), connect: Iterable[str] = ()
) -> zenoh.Config:
    """A peer configuration on loopback only, multicast scouting off."""
    listen, connect = list(listen), list(connect)
    for ep in listen + connect:
        if not ep.startswith("tcp/127.0.0.1:"):
            raise TransportError(f"endpoint {ep!r} is not on loopback (tcp/127.0.0.1:PORT)")
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("peer"))
    conf.insert_json5("listen/endpoints", json.dumps(listen))
    conf.insert_json5("connect/endpoints", json.dumps(connect))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return conf


ZENOH_MULTICAST = "224.0.0.224:7446"  # Zenoh's scouting address where a config file names none
LOCAL_PROTOCOLS = ("unixsock-stream", "unixpipe")  # links that never leave the machine


def on_loopback(endpoint: str) -> bool:
    """Whether a Zenoh endpoint (`proto/host:port[?...][#...]`) stays on this machine: a loopback
    address, `localhost`, or a local socket."""
    proto, _, address = endpoint.partition("/")
    if proto in LOCAL_PROTOCOLS:
        return True
    host = address.split("?")[0].split("#")[0].rpartition(":")[0].strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # a host name: it may resolve to anything


def _for_mode(value: Any, mode: str) -> list[str]:
    """The endpoints of `mode` in a config value that is a list or a per-mode dict."""
    if isinstance(value, dict):
        value = value.get(mode) or []
    return [str(v) for v in value or []]


def beyond_loopback(conf: zenoh.Config) -> list[str]:
    """What a configuration opens beyond loopback, in words: the listen and connect endpoints off loopback
    (with Zenoh's defaults where it names none: a peer listens on tcp/[::]:0) and multicast scouting."""
    mode = json.loads(conf.get_json("mode")) or "peer"
    opened = []
    for what, key in (("listens on", "listen/endpoints"), ("connects to", "connect/endpoints")):
        off = [ep for ep in _for_mode(json.loads(conf.get_json(key)), mode) if not on_loopback(ep)]
        if off:
            opened.append(f"{what} {', '.join(off)}")
    if json.loads(conf.get_json("scouting/multicast/enabled")) is not False:
        address = json.loads(conf.get_json("scouting/multicast/address")) or ZENOH_MULTICAST
        opened.append(f"scouts by multicast on {address}")
    return opened


def load_config(config_file: str | Path) -> zenoh.Config:
    """A Zenoh JSON5 config file, used as it is (`ConfigError` if Zenoh refuses it); one warning line on
    stderr names what it opens beyond loopback: the user's choice, but not the project's default."""
    try:
        conf = zenoh.Config.from_file(str(config_file))
    except zenoh.ZError as exc:
        raise ConfigError(f"--zenoh-config {config_file}: {exc}") from exc
    if opened := beyond_loopback(conf):
        print(f"warning: --zenoh-config {config_file} {'; '.join(opened)} (beyond loopback)", file=sys.stderr)
    return conf


def open_session(
    config_file: str | Path | None = None,
    *,
    listen: Iterable[str] = ("tcp/127.0.0.1:0",),
    connect: Iterable[str] = (),
) -> zenoh.Session:
    """Open a Zenoh session from `config_file` (`load_config`) or the loopback default."""
    conf = load_config(config_file) if config_file is not None else loopback_config(listen, connect)
    try:
        return zenoh.open(conf)
    except zenoh.ZError as exc:
        raise TransportError(
            f"cannot open a Zenoh session ({config_file or 'loopback default'}): {exc}"
        ) from exc


@dataclass
class Counts:
    """Message counts of one publisher or one subscriber: published, received, dropped as undecodable,
    and (a publisher's) lost on purpose by the bus's `LossModel`."""

    published: int = 0
    received: int = 0
    malformed: int = 0
    subscribers: int = 0
    lost_by_fault: int = 0


class Publisher:
    """Encodes and puts messages on one key."""

    def __init__(self, bus: Bus, name: str) -> None:
        self.bus = bus
        self.key = bus.key(name)
        self._pub = bus.session.declare_publisher(self.key)
        self.counts = bus.counts_for(self.key, subscriber=False)
        self.lossy = bus.loss is not None and name in LOSSY

    def put(self, message: Any) -> None:
        """Encode and put `message`; on a lossy key it may be lost instead (`LossModel`, counted)."""
        payload = messages.encode(message)
        if self.lossy and self.bus.lost(self.key):
            self.counts.lost_by_fault += 1
            return
        self._pub.put(payload)
        self.counts.published += 1

    def put_raw(self, payload: bytes) -> None:
        """Put bytes as they are (tests use this to send malformed payloads)."""
        self._pub.put(payload)
        self.counts.published += 1

    def undeclare(self) -> None:
        self._pub.undeclare()


def _decode(sample: zenoh.Sample, cls: type[T], counts: Counts) -> T | None:
    """The message of a sample, counted as received; None (counted as malformed) if it does not decode."""
    try:
        msg = messages.decode(sample.payload.to_bytes(), cls)
    except DecodeError:
        counts.malformed += 1
        return None
    counts.received += 1
    return msg


class Queue(Generic[T]):
    """A subscriber that keeps every decoded sample, in arrival order (no drops)."""

    def __init__(self, bus: Bus, name: str, cls: type[T]) -> None:
        self.key = bus.key(name)
        self.cls = cls
        self.lossy = name in LOSSY  # its publishers' `LossModel` may lose messages (`Bus.lost` says which)
        self.counts = bus.counts_for(self.key, subscriber=True)
        self._q: queue.Queue[T] = queue.Queue()
        self.arrivals: queue.Queue[float] | None = None
        self._sub = bus.session.declare_subscriber(self.key, self._on_sample)

    def stamp_arrivals(self) -> None:
        """Also record each sample's arrival wall time (`time.perf_counter`, one clock for every process
        on a machine) in `arrivals`, in the order of the samples, for latency measurements."""
        self.arrivals = queue.Queue()

    def _on_sample(self, sample: zenoh.Sample) -> None:
        msg = _decode(sample, self.cls, self.counts)
        if msg is None:
            return
        if self.arrivals is not None:
            self.arrivals.put(time.perf_counter())
        self._q.put(msg)

    def get(self, timeout: float | None = None) -> T | None:
        """The next sample, waiting up to `timeout` [s] (wall time); None on timeout."""
        try:
            return self._q.get(timeout=timeout)
        except queue.Empty:
            return None

    def drain_stamped(self) -> list[tuple[float, T]]:
        """Every sample waiting now, each with its arrival wall time [s] (`stamp_arrivals` first)."""
        if self.arrivals is None:
            raise RuntimeError(f"{self.key}: drain_stamped() needs stamp_arrivals() first")
        return [(self.arrivals.get(), m) for m in self.drain()]  # each stamp is put before its sample

    def drain(self) -> list[T]:
        """Every sample waiting now."""
        out = []
        while True:
            try:
                out.append(self._q.get_nowait())
            except queue.Empty:
                return out

    def undeclare(self) -> None:
        self._sub.undeclare()


class Latest(Generic[T]):
    """A keep-latest subscriber: a Zenoh ring channel of one; older samples are overwritten."""

    def __init__(self, bus: Bus, name: str, cls: type[T]) -> None:
        self.key = bus.key(name)
        self.cls = cls
        self.counts = bus.counts_for(self.key, subscriber=True, keep_latest=True)
        self._sub = bus.session.declare_subscriber(self.key, zenoh.handlers.RingChannel(1))

    def get(self, timeout: float | None = None, poll_s: float = 0.0005) -> T | None:
        """The newest sample, waiting up to `timeout` [s] for one; None on timeout."""
        end = None if timeout is None else time.monotonic() + timeout
        while True:
            msg = self.latest()
            if msg is not None or (end is not None and time.monotonic() >= end):
                return msg
            time.sleep(poll_s)

    def latest(self) -> T | None:
        """The newest sample since the last call, or None."""
        sample = self._sub.try_recv()
        return None if sample is None else _decode(sample, self.cls, self.counts)

    def undeclare(self) -> None:
        self._sub.undeclare()


@dataclass
class Bus:
    """A session and a key prefix; hands out publishers and subscribers, and counts per key."""

    session: zenoh.Session
    prefix: str = "tt"
    loss: LossModel | None = None
    frame: tuple[int, int] = (0, 0)  # (trial, seq) of the frame being handled: what `loss` draws from
    counts: dict[str, Counts] = field(default_factory=dict)
    _subs: list[tuple[str, Counts]] = field(default_factory=list)
    _reuse: list[tuple[str, Counts]] = field(default_factory=list)
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def __post_init__(self) -> None:
        if not self.prefix or any(c in self.prefix for c in "*$?#") or self.prefix.strip("/") != self.prefix:
            raise TransportError(f"key prefix {self.prefix!r}: use a plain key like 'tt' or 'rig2/tt'")

    def key(self, name: str) -> str:
        """The key expression of a logical name (`KEYS`) or a relative key under the prefix."""
        return f"{self.prefix}/{KEYS.get(name, name)}"

    def lost(self, key: str, frame: tuple[int, int] | None = None) -> bool:
        """Whether this bus's `LossModel` loses the message on `key` (a full key) of `frame` (trial, seq;
        default: the frame being handled). The draw takes the key without this bus's prefix, so that a
        trial loses the same messages under any prefix (a campaign's chunks each have their own)."""
        if self.loss is None:
            return False
        trial, seq = self.frame if frame is None else frame
        return self.loss.lost(key.removeprefix(f"{self.prefix}/"), trial, seq)

    def counts_for(self, key: str, subscriber: bool, keep_latest: bool = False) -> Counts:
        """The counts of a new publisher (shared per key) or of a new subscriber (its own); a keep-latest
        subscriber (`Latest`) skips older samples on purpose and is not held to receive them all."""
        with self._lock:
            if not subscriber:
                return self.counts.setdefault(key, Counts())
            kind = 0 if keep_latest else 1
            found = [i for i, (k, c) in enumerate(self._reuse) if k == key and c.subscribers == kind]
            mine = self._reuse.pop(found[0])[1] if found else Counts(subscribers=kind)
            self._subs.append((key, mine))
            return mine

    def carry_counts(self, old: Bus) -> None:
        """Count on in `old`'s counts: a node started in the place of `old`'s (the `restart` fault) is
        one node to the message accounting, its new subscriptions adding to the old ones' receipts. Call
        before the new node subscribes."""
        with self._lock:
            self.counts = old.counts
            self._reuse = list(old._subs)

    def publisher(self, name: str) -> Publisher:
        return Publisher(self, name)

    def queue(self, name: str, cls: type[T]) -> Queue[T]:
        return Queue(self, name, cls)

    def latest(self, name: str, cls: type[T]) -> Latest[T]:
        return Latest(self, name, cls)

    def summary(self) -> dict[str, dict[str, int]]:
        """Per key: messages published, subscribers and what they received, malformed; keep-latest
        subscribers and what they took apart ("latest_subscribers", "latest_received")."""
        with self._lock:
            out = {
                k: {**_ROW, "published": c.published, "lost_by_fault": c.lost_by_fault}
                for k, c in self.counts.items()
            }
            for key, c in self._subs:
                row = out.setdefault(key, dict(_ROW))
                latest = "latest_" if c.subscribers == 0 else ""
                row[latest + "subscribers"] += 1
                row[latest + "received"] += c.received
                row["malformed"] += c.malformed
            return dict(sorted(out.items()))


_ROW = {
    "published": 0,
    "subscribers": 0,
    "received": 0,
    "latest_subscribers": 0,
    "latest_received": 0,
    "malformed": 0,
    "lost_by_fault": 0,
}


def merge_summaries(parts: Iterable[dict[str, dict[str, int]]]) -> dict[str, dict[str, int]]:
    """Add up the summaries of several buses (processes) and count the lost messages per key:
    every subscriber should have received every message published on its key (heartbeats aside;
    keep-latest subscribers take only the newest by design)."""
    total: dict[str, dict[str, int]] = {}
    for part in parts:
        for key, row in part.items():
            acc = total.setdefault(key, dict(_ROW))
            for k in acc:
                acc[k] += row.get(k, 0)
    for key, row in total.items():
        if key.endswith("/heartbeat"):
            # liveness and shutdown signalling, sent outside lockstep (a node's last heartbeat may reach
            # another before or after that one takes its counts): not part of the loss accounting
            row["lost"] = 0
        else:
            row["lost"] = row["published"] * row["subscribers"] - row["received"] if row["subscribers"] else 0
    return dict(sorted(total.items()))
