"""Transport over real Zenoh sessions on loopback: typed queues lose nothing, keep-latest keeps the newest,
malformed payloads are counted and dropped, and nothing but loopback is ever configured."""

from __future__ import annotations

import json
import time

import pytest

from ttbot.errors import TransportError
from ttbot.messages import Heartbeat
from ttbot.transport import Bus, free_loopback_port, loopback_config, open_session


@pytest.fixture
def two_buses():
    port = free_loopback_port()
    a = open_session(listen=[f"tcp/127.0.0.1:{port}"])
    b = open_session(connect=[f"tcp/127.0.0.1:{port}"])
    yield Bus(a, prefix="test"), Bus(b, prefix="test")
    a.close()
    b.close()


def wait_for(cond, timeout=5.0):
    end = time.monotonic() + timeout
    while not cond() and time.monotonic() < end:
        time.sleep(0.01)
    return cond()


def connect(pub, *subs) -> None:
    """Wait until `pub` reaches every subscriber: probe payloads (undecodable, so counted as malformed)
    until each has seen one; then reset their counts."""

    def reached() -> bool:
        pub.put_raw(b"probe")
        time.sleep(0.01)
        for q in subs:
            if not hasattr(q, "drain"):
                q.latest()  # a keep-latest subscriber decodes (and counts) when read
        return all(q.counts.malformed > 0 for q in subs)

    assert wait_for(reached, timeout=10)
    time.sleep(0.05)
    for q in subs:
        if hasattr(q, "drain"):
            q.drain()
        elif hasattr(q, "latest"):
            q.latest()
        q.counts.received = q.counts.malformed = 0


def beat(i: int) -> Heartbeat:
    return Heartbeat(t=float(i), node="n", seq=i, status="ok")


def test_queue_receives_every_message_in_order_across_sessions(two_buses):
    """200 messages from one session arrive, all and in order, at a queue in another."""
    a, b = two_buses
    q = b.queue("heartbeat", Heartbeat)
    pub = a.publisher("heartbeat")
    connect(pub, q)
    for i in range(200):
        pub.put(beat(i))
    assert wait_for(lambda: q.counts.received == 200)
    assert [m.seq for m in q.drain()] == list(range(200))


def test_latest_keeps_only_the_newest(two_buses):
    """A keep-latest subscriber sees the newest sample, not the backlog."""
    a, b = two_buses
    latest = b.latest("heartbeat", Heartbeat)
    pub = a.publisher("heartbeat")
    connect(pub, latest)
    for i in range(50):
        pub.put(beat(i))
    time.sleep(0.3)
    msg = latest.latest()
    assert msg is not None and msg.seq == 49
    assert latest.latest() is None


def test_skipped_samples_of_a_keep_latest_subscriber_are_not_lost_messages(two_buses):
    """The loss accounting holds a queue to every message of its key, not a keep-latest subscriber,
    which skips older samples by design: 50 published, a queue takes 50, a keep-latest 1, none lost."""
    from ttbot.transport import merge_summaries

    a, b = two_buses
    q, latest = b.queue("frames", Heartbeat), b.latest("frames", Heartbeat)
    pub = a.publisher("frames")
    connect(pub, q, latest)
    pub.counts.published = 0  # the probes
    for i in range(50):
        pub.put(beat(i))
    assert wait_for(lambda: q.counts.received == 50)
    time.sleep(0.1)
    assert latest.latest() is not None
    row = merge_summaries([a.summary(), b.summary()])["test/camera/frames"]
    assert row["published"] == 50 and row["received"] == 50 and row["latest_received"] == 1
    assert (row["subscribers"], row["latest_subscribers"], row["lost"]) == (1, 1, 0)


def test_malformed_payloads_are_counted_and_dropped(two_buses):
    """Garbage on a key is counted as malformed; the good messages still arrive."""
    a, b = two_buses
    q = b.queue("heartbeat", Heartbeat)
    pub = a.publisher("heartbeat")
    connect(pub, q)
    pub.put_raw(b"\x00garbage")
    pub.put(beat(1))
    assert wait_for(lambda: q.counts.received == 1 and q.counts.malformed == 1)


def test_prefix_separates_rigs(two_buses):
    """Two prefixes on one network do not hear each other."""
    a, b = two_buses
    other = Bus(b.session, prefix="rig2")
    q_other, q_same = other.queue("heartbeat", Heartbeat), b.queue("heartbeat", Heartbeat)
    pub = a.publisher("heartbeat")
    connect(pub, q_same)
    pub.put(beat(0))
    assert wait_for(lambda: q_same.counts.received == 1)
    time.sleep(0.1)
    assert q_other.counts.received == 0


def test_default_config_is_loopback_only_without_multicast():
    """The default config listens on 127.0.0.1 and has multicast scouting off."""
    conf = loopback_config()
    assert json.loads(conf.get_json("listen/endpoints")) == ["tcp/127.0.0.1:0"]
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False


def test_non_loopback_endpoints_are_refused():
    """An endpoint off loopback is an error, never a socket."""
    with pytest.raises(TransportError, match="loopback"):
        loopback_config(listen=["tcp/0.0.0.0:7447"])


def test_bad_prefix_is_refused():
    """A prefix with wildcards is refused."""
    session = open_session()
    try:
        with pytest.raises(TransportError):
            Bus(session, prefix="tt/*")
    finally:
        session.close()
