"""The Zenoh bridge over real Zenoh sessions on loopback: states flow at 500 Hz of bridge time, a
trajectory sent by ZenohDriver is executed, rejections, the e-stop and stale commands are reported;
hostile commands (garbage, NaN, unbounded, unsafe between their samples) are each rejected with a
reason and counted, and a flood of them never stalls the state stream."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from waiting import wait_for

import robots
from robots.swing import swing, typical_swing
from robots.trajectory import JointState, JointTrajectory
from ttbot import messages
from ttbot.errors import ConfigError, SafetyViolation
from ttbot.messages import ArmCommand, Heartbeat
from ttbot.nodes.bridge import Bridge, ZenohDriver, parse_status, status_text
from ttbot.nodes.bridge_checker import BridgeConfig
from ttbot.transport import Bus, free_loopback_port, open_session

SPEC = robots.load("kr6")


@pytest.fixture
def served():
    """A bridge serving the kr6 in a thread (one session), and a ZenohDriver in another session."""
    port = free_loopback_port()
    a = open_session(listen=[f"tcp/127.0.0.1:{port}"])
    b = open_session(connect=[f"tcp/127.0.0.1:{port}"])
    bridge = Bridge(SPEC, Bus(a, prefix="bt"))
    client_bus = Bus(b, prefix="bt")
    client = ZenohDriver(SPEC, client_bus)
    states = client_bus.queue("state", JointState)
    time.sleep(0.3)  # let the subscriptions propagate between the peers
    stop = threading.Event()
    thread = threading.Thread(target=bridge.run, args=(stop,), daemon=True)
    thread.start()
    yield bridge, client, client_bus, states
    stop.set()
    thread.join(timeout=5)
    a.close()
    b.close()


def _plan_from(client, q_to, dq_to=None, lead_s=0.03):
    s = client.state()
    return swing(SPEC, s.q, q_to, dq_to, t0=s.t + lead_s)


def test_round_trip_states_at_500_hz_and_a_trajectory_executed(served):
    """The client receives every joint state, 2 ms of bridge time apart (500 Hz >= 250 Hz), and a
    swing it sends is executed: the arm arrives at the target and the bridge reports it finished."""
    bridge, client, _, states = served
    first = client.wait_for_state()
    np.testing.assert_allclose(first.q, SPEC.q_ready, atol=1e-6)
    assert wait_for(lambda: states.counts.received >= 300)
    ts = np.array([s.t for s in states.drain()])
    assert np.all(np.diff(ts) == pytest.approx(0.002, abs=1e-9))
    target = SPEC.q_ready + np.array([0.3, 0.2, -0.2, 0.3, -0.3, 0.4])
    client.send(_plan_from(client, target))
    assert wait_for(lambda: client.status.accepted == 1)
    assert wait_for(lambda: client.status.mode == "hold" and np.abs(client.state().q - target).max() < 1e-4)
    assert client.status.reason == "trajectory finished"


def test_rejections_are_reported_by_both_sides(served):
    """A trajectory starting far from the arm is refused by the client; one sent past the client's
    check is rejected by the bridge, whose heartbeat gives the reason; the arm keeps holding."""
    bridge, client, bus, _ = served
    client.wait_for_state()
    far = swing(SPEC, SPEC.q_ready + 0.5, SPEC.q_ready, t0=client.state().t + 0.03)
    with pytest.raises(SafetyViolation, match="starts far"):
        client.send(far)
    raw = bus.publisher("command")
    raw.put(far)
    assert wait_for(lambda: client.status.rejected == 1)
    assert np.abs(client.state().q - SPEC.q_ready).max() < 1e-6


def test_estop_wins_and_resume_releases_it(served):
    """After the client's e-stop the bridge reports "estop", the client refuses to send, and resume
    brings the bridge back to "hold"."""
    bridge, client, _, _ = served
    client.wait_for_state()
    client.send(_plan_from(client, SPEC.q_ready + 0.4))
    assert wait_for(lambda: client.status.mode == "tracking")
    client.estop()
    assert wait_for(lambda: client.status.mode == "estop")
    with pytest.raises(SafetyViolation, match="e-stop"):
        client.send(_plan_from(client, SPEC.q_ready))
    assert wait_for(lambda: np.abs(client.state().dq).max() < 1e-3)
    client.release_estop()
    assert wait_for(lambda: client.status.mode == "hold")


def test_stale_commands_brake_the_arm_and_the_bridge_says_so(served):
    """A trajectory ending at hitting speed with nothing after it: the bridge reports that commands
    went stale and brakes the arm to rest."""
    bridge, client, _, _ = served
    client.wait_for_state()
    s = client.state()
    client.send(typical_swing(SPEC, t0=s.t + 0.03))
    seen = []

    def stale_seen():
        st = client.status
        seen.append(st.reason)
        return any("commands stale" in r for r in seen)

    assert wait_for(stale_seen)
    assert wait_for(lambda: client.status.mode == "hold" and np.abs(client.state().dq).max() < 1e-3)


def test_status_text_round_trip():
    """parse_status reads back what status_text writes, reasons with semicolons included."""
    from robots.commander import Status

    s = Status("stopping", "commands stale; trajectory ended", 1.0, rejected=2, accepted=5)
    back = parse_status(status_text(s), 1.0)
    assert (back.mode, back.reason, back.accepted, back.rejected) == (s.mode, s.reason, 5, 2)


def _at_rest(t0, duration_s, samples=2, q=SPEC.q_ready):
    """A trajectory holding `q` from `t0` [s] for `duration_s` [s], in `samples` samples."""
    z = np.zeros((samples, SPEC.nq))
    return JointTrajectory(
        t0, SPEC.joint_names, np.linspace(0.0, duration_s, samples), np.tile(q, (samples, 1)), z, z
    )


def _sparse_over_a6_limit(t0):
    """From rest at the ready pose, A6 to 0.2 rad below its upper limit and back: every sample lies
    within the limits, the cubic between the middle two rises 0.25 rad, past the limit."""
    q = np.tile(SPEC.q_ready, (4, 1))
    q[1:3, 5] = SPEC.q_max[5] - 0.2
    dq = np.zeros_like(q)
    dq[1, 5], dq[2, 5] = 2.0, -2.0
    return JointTrajectory(t0, SPEC.joint_names, np.array([0.0, 1.0, 1.5, 2.5]), q, dq, np.zeros_like(q))


def _hostile(now):
    """(what, payload, the reason's expected words) of each kind of hostile command, at the bridge's
    time `now` [s]."""
    nan = _at_rest(now, 1.0)
    q = nan.q.copy()
    q[1, 2] = np.nan
    nan = JointTrajectory(nan.t0, nan.names, nan.times, q, nan.dq, nan.ddq)
    enc = messages.encode
    return [
        ("garbage", np.random.default_rng(0).bytes(300), "malformed command: not a ttbot message"),
        ("truncated", enc(_at_rest(now, 1.0))[:-5], "malformed command"),
        ("NaN", enc(nan), "malformed command: field 'q' holds a non-finite value"),
        ("infinite t0", enc(_at_rest(float("inf"), 1.0)), "malformed command: field 't0' holds a non-finite"),
        ("1e300 s long", enc(_at_rest(now, 1e300)), "lasts 1e+300 s, over max_duration_s"),
        ("t0 = 1e308", enc(_at_rest(1e308, 1.0)), "more than max_start_ahead_s"),
        ("600 s at rest", enc(_at_rest(now, 600.0)), "lasts 600 s, over max_duration_s"),
        ("too many samples", enc(_at_rest(now, 1.0, samples=20_001)), "of max_samples samples"),
        ("over A6 between samples", enc(_sparse_over_a6_limit(now)), "joint_a6 is above its upper position"),
    ]


def _next_rejection(beats, timeout=30.0):
    """The status in the next "rejected; <why>; ..." heartbeat, or None if none comes within
    `timeout` [s] (wall time)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        beat = beats.get(timeout=0.05)
        if beat is not None and beat.status.startswith("rejected; "):
            return parse_status(beat.status)
    return None


def test_each_hostile_command_is_rejected_with_its_reason_and_counted(served):
    """Garbage, truncated and non-finite payloads, an enormous duration, a start in 1e308 s, 600 s at
    rest, too many samples, a path past a joint limit between samples, an unknown and a malformed
    control: each one is rejected, its reason heartbeated and counted, and the arm holds its pose
    while the bridge keeps publishing its state."""
    bridge, client, bus, states = served
    client.wait_for_state()
    beats = bus.queue("heartbeat", Heartbeat)
    assert wait_for(lambda: beats.counts.received > 0)
    raw, control = bus.publisher("command"), bus.publisher("arm_control")
    cases = _hostile(client.state().t)
    cases += [
        ("unknown control", messages.encode(ArmCommand(0.0, "dance", "")), "unknown arm control 'dance'")
    ]
    cases += [("malformed control", b"TT\x07\x01", "malformed control: truncated")]
    for n, (what, payload, words) in enumerate(cases, start=1):
        (control if "control" in what else raw).put_raw(payload)
        status = _next_rejection(beats)
        assert status is not None and words in status.reason and status.rejected == n, (what, status)
    received = states.counts.received
    assert wait_for(lambda: states.counts.received > received + 50)
    assert client.status.accepted == 0 and client.status.mode == "hold"
    assert np.abs(client.state().q - SPEC.q_ready).max() < 1e-6


def test_a_flood_of_bad_commands_never_stalls_the_state_stream(served):
    """While the hostile commands arrive for 1.5 s, a few thousand a second, with costly ones among
    them (20 000 samples over 29 s, far from the arm: decoded and checked in full, some 30 a second
    to keep the checker busy), consecutive states reach a client at most 0.2 s apart (500 Hz
    nominal, a loaded CI machine allowed for: the point is no stall of seconds) and nothing is
    accepted; afterwards a planner-like stroke (5 ms samples) moves the arm to its target."""
    bridge, client, bus, _ = served
    client.wait_for_state()
    stamped = bus.queue("state", JointState)
    stamped.stamp_arrivals()
    assert wait_for(lambda: stamped.counts.received > 20)
    now = client.state().t
    light = [payload for _, payload, _ in _hostile(now)]
    costly = messages.encode(_at_rest(now, 29.0, samples=20_000, q=SPEC.q_ready + [0.5, 0, 0, 0, 0, 0]))
    raw = bus.publisher("command")
    end, batch = time.monotonic() + 1.5, 0
    while time.monotonic() < end:
        for payload in light + ([costly] if batch % 10 == 0 else []):
            raw.put_raw(payload)
        batch += 1
        time.sleep(0.002)
    time.sleep(0.3)  # the states sent at the flood's end arrive
    arrivals = []
    while stamped.arrivals is not None and not stamped.arrivals.empty():
        arrivals.append(stamped.arrivals.get_nowait())
    gaps = np.diff(arrivals)
    assert len(arrivals) > 100 and gaps.max() < 0.2, f"largest gap between states {gaps.max():.3f} s"
    assert client.status.rejected > 50 and client.status.accepted == 0
    target = SPEC.q_ready + np.array([0.3, 0.2, -0.2, 0.3, -0.3, 0.4])
    s = client.state()
    client.send(swing(SPEC, s.q, target, t0=s.t + 0.03, dt_s=0.005))
    assert wait_for(lambda: client.status.accepted == 1)
    assert wait_for(lambda: client.status.mode == "hold" and np.abs(client.state().q - target).max() < 1e-3)


def test_bridge_config_bounds_are_validated():
    """Bounds that would admit nothing are refused, naming the field."""
    with pytest.raises(ConfigError, match="max_duration_s"):
        BridgeConfig(max_duration_s=0.0)
    with pytest.raises(ConfigError, match="max_samples"):
        BridgeConfig(max_samples=0)
