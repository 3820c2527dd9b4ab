"""Transport over real Zenoh sessions on loopback: typed queues lose nothing, keep-latest keeps the newest,
malformed payloads are counted and dropped, and nothing but loopback is ever configured."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from ttbot.errors import ConfigError, TransportError
from ttbot.messages import Heartbeat
from ttbot.transport import Bus, free_loopback_port, load_config, loopback_config, on_loopback, open_session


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


def test_a_stamped_queue_drains_each_message_with_its_arrival_time(two_buses):
    """With `stamp_arrivals`, `drain_stamped` pairs every message, in order, with a non-decreasing wall
    time of its arrival; without it, the call says what is missing."""
    a, b = two_buses
    q = b.queue("heartbeat", Heartbeat)
    with pytest.raises(RuntimeError, match="stamp_arrivals"):
        q.drain_stamped()
    q.stamp_arrivals()
    pub = a.publisher("heartbeat")
    connect(pub, q)  # its probes do not decode: nothing queued
    start = time.perf_counter()
    for i in range(50):
        pub.put(beat(i))
    assert wait_for(lambda: q.counts.received == 50)
    got = q.drain_stamped()
    stamps = [t for t, _ in got]
    assert [m.seq for _, m in got] == list(range(50))
    assert stamps == sorted(stamps) and start <= stamps[0] and stamps[-1] <= time.perf_counter()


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


def test_endpoints_on_loopback_are_told_apart():
    """Loopback addresses, localhost and local sockets stay on the machine; any other address or a host
    name (it may resolve anywhere) does not."""
    local = ["tcp/127.0.0.1:7447", "tls/localhost:7447", "tcp/[::1]:7447", "udp/127.0.0.5:1?x=y#z=w"]
    assert all(on_loopback(ep) for ep in local + ["unixsock-stream//tmp/zenoh.sock"])
    assert not any(
        on_loopback(ep) for ep in ["tcp/0.0.0.0:7447", "tcp/[::]:0", "tls/10.0.0.2:7447", "tls/rig:7447"]
    )


def test_a_config_file_beyond_loopback_is_named_in_one_warning_line(tmp_path, capsys):
    """A file that listens or connects off loopback, or leaves multicast scouting on (Zenoh's default), is
    loaded as it is, with one line on stderr naming what it opens; Zenoh's default listen endpoint of a
    router that names none (every interface) counts too. Nothing is opened here."""
    wide = tmp_path / "wide.json5"
    wide.write_text(
        '{mode: "peer", listen: {endpoints: ["tcp/0.0.0.0:7447", "tcp/127.0.0.1:0"]},'
        ' connect: {endpoints: ["tls/192.168.1.10:7447"]}}'
    )
    conf = load_config(wide)
    assert json.loads(conf.get_json("connect/endpoints")) == ["tls/192.168.1.10:7447"]
    assert capsys.readouterr().err == (
        f"warning: --zenoh-config {wide} listens on tcp/0.0.0.0:7447; connects to tls/192.168.1.10:7447;"
        " scouts by multicast on 224.0.0.224:7446 (beyond loopback)\n"
    )
    router = tmp_path / "router.json5"
    router.write_text('{mode: "router", scouting: {multicast: {enabled: false}}}')
    load_config(router)
    assert (
        capsys.readouterr().err
        == f"warning: --zenoh-config {router} listens on tcp/[::]:7447 (beyond loopback)\n"
    )


def test_loopback_config_files_load_without_a_warning(tmp_path, capsys):
    """A file on loopback with multicast scouting off, and every shipped deployment config, load silently."""
    local = tmp_path / "local.json5"
    local.write_text(
        '{mode: "client", connect: {endpoints: ["tls/localhost:7447", "tcp/[::1]:7448"]},'
        " scouting: {multicast: {enabled: false}}}"
    )
    shipped = sorted((Path(__file__).resolve().parents[1] / "configs" / "zenoh").glob("*.json5"))
    assert len(shipped) >= 4
    for f in [local, *shipped]:
        load_config(f)
    assert capsys.readouterr().err == ""


def test_a_bad_config_file_is_a_config_error(tmp_path):
    """A file Zenoh refuses (unknown field, or missing) is a ConfigError naming it."""
    bad = tmp_path / "bad.json5"
    bad.write_text('{mode: "peer", listn: {}}')
    for f in (bad, tmp_path / "missing.json5"):
        with pytest.raises(ConfigError, match=str(f)):
            load_config(f)
