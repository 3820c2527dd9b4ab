"""Authorised peers only: the shipped deployment (configs/zenoh/) over real mutual-TLS Zenoh sessions on
loopback, with certificates made by `ttbot certs` at test time. The router runs in this process (a
session in router mode) and serves the real Bridge's arm; only the planner's commands reach the bridge,
only the operator's controls, and a session without a certificate of the deployment's CA gets nowhere."""

from __future__ import annotations

import json
import stat
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from waiting import wait_for

import robots
from robots.swing import swing
from robots.trajectory import JointTrajectory
from ttbot.cli import main
from ttbot.credentials import IDENTITIES, make_certificates
from ttbot.errors import ConfigError, SafetyViolation, TransportError
from ttbot.messages import ArmCommand, Heartbeat
from ttbot.nodes.bridge import Bridge, ZenohDriver
from ttbot.transport import Bus, free_loopback_port, open_session

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "configs" / "zenoh"
SPEC = robots.load("kr6")


@pytest.fixture
def deployment(tmp_path, monkeypatch):
    """The shipped configs, moved to a free loopback port, under tmp_path/configs/zenoh with certificates
    made there by `ttbot certs`; the working directory is tmp_path (the configs' paths are relative)."""
    port = free_loopback_port()
    configs = tmp_path / "configs" / "zenoh"
    configs.mkdir(parents=True)
    for f in SHIPPED.glob("*.json5"):
        text = f.read_text()
        assert "tls/127.0.0.1:7447" in text, f"{f.name} no longer on the shipped endpoint"
        (configs / f.name).write_text(text.replace("tls/127.0.0.1:7447", f"tls/127.0.0.1:{port}"))
    monkeypatch.chdir(tmp_path)
    assert main(["certs"]) == 0
    return port


@pytest.fixture
def served(deployment):
    """The router, the Bridge serving the kr6 in a thread, and `join(identity)`: a ZenohDriver on a session
    of that identity's shipped config."""
    sessions = [open_session("configs/zenoh/router.json5")]
    sessions.append(open_session("configs/zenoh/bridge.json5"))
    bridge = Bridge(SPEC, Bus(sessions[-1]))

    def join(identity: str) -> ZenohDriver:
        sessions.append(open_session(f"configs/zenoh/{identity}.json5"))
        return ZenohDriver(SPEC, Bus(sessions[-1]))

    stop = threading.Event()
    thread = threading.Thread(target=bridge.run, args=(stop,), daemon=True)
    thread.start()
    yield bridge, join
    stop.set()
    thread.join(timeout=5)
    for s in reversed(sessions):
        s.close()


def plan_from(client: ZenohDriver, q_to: np.ndarray) -> JointTrajectory:
    """A swing from the arm's last state to `q_to`, starting 0.2 s after that state: enough for the
    command to cross the router to the bridge on a loaded machine before its start has passed."""
    s = client.state()
    return swing(SPEC, s.q, q_to, t0=s.t + 0.2)


def test_certs_are_signed_per_identity_and_keys_are_private(deployment):
    """`ttbot certs` writes the CA and a certificate and key per identity, every key mode 0600; the
    router's certificate names loopback and each `--host`; an identity that is not a plain name is refused."""
    certs = Path("configs/zenoh/certs")
    assert {p.name for p in certs.iterdir()} == {"ca.pem", "ca.key"} | {
        f"{n}.{ext}" for n in IDENTITIES for ext in ("pem", "key")
    }
    assert all(stat.S_IMODE(k.stat().st_mode) == 0o600 for k in certs.glob("*.key"))
    assert main(["certs", "--out", "lan", "--identity", "router", "--host", "10.1.2.3"]) == 0
    san = subprocess.run(
        ["openssl", "x509", "-noout", "-ext", "subjectAltName", "-in", "lan/router.pem"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert all(name in san for name in ("DNS:localhost", "IP Address:127.0.0.1", "IP Address:10.1.2.3"))
    with pytest.raises(ConfigError, match="identity"):
        make_certificates(certs, ["planner/../x"])


def test_only_the_planner_commands_the_arm(served):
    """A trajectory put on arm/command by perception or the operator (connected: perception's heartbeat
    arrives) never reaches the bridge; the planner's does, and moves the arm to its target."""
    bridge, join = served
    planner, perception, operator = join("planner"), join("perception"), join("operator")
    beats = planner.bus.queue("heartbeat", Heartbeat)
    for client in (planner, perception, operator):
        client.wait_for_state()
    time.sleep(0.2)  # the subscriptions reach every client through the router
    perception.bus.publisher("heartbeat").put(Heartbeat(t=0.0, node="perception", seq=1, status="ready"))
    assert wait_for(lambda: any(b.node == "perception" for b in beats.drain()))
    target = SPEC.q_ready + np.array([0.3, 0.2, -0.2, 0.3, -0.3, 0.4])
    for intruder in (perception, operator):
        intruder.bus.publisher("command").put(plan_from(intruder, target))
    planner.send(plan_from(planner, target))
    assert wait_for(lambda: np.abs(planner.state().q - target).max() < 1e-4)
    time.sleep(0.3)
    assert bridge.commands_received == 1
    assert (planner.status.accepted, planner.status.rejected) == (1, 0)


def test_the_operators_estop_wins_and_only_the_operator_releases_it(served):
    """The operator's e-stop stops the planner's swing; the bridge then rejects the planner's trajectory,
    never receives the planner's or perception's resume, and releases the arm on the operator's."""
    bridge, join = served
    planner, perception, operator = join("planner"), join("perception"), join("operator")
    for client in (planner, perception, operator):
        client.wait_for_state()
    time.sleep(0.2)
    planner.send(plan_from(planner, SPEC.q_ready + 0.4))
    assert wait_for(lambda: planner.status.mode == "tracking")
    operator.estop()
    assert wait_for(lambda: planner.status.mode == "estop")
    with pytest.raises(SafetyViolation, match="e-stop"):
        planner.send(plan_from(planner, SPEC.q_ready))
    planner.bus.publisher("command").put(plan_from(planner, SPEC.q_ready))  # past the client's own check
    assert wait_for(lambda: planner.status.rejected == 1)
    assert wait_for(lambda: np.abs(planner.state().dq).max() < 1e-3)
    planner.release_estop()
    perception.release_estop()
    time.sleep(0.3)
    assert planner.status.mode == "estop"
    assert bridge.controls_received == 1
    operator.release_estop()
    assert wait_for(lambda: planner.status.mode == "hold")
    assert bridge.controls_received == 2


def test_sessions_without_a_certificate_of_the_ca_get_nowhere(served, deployment):
    """A client without a certificate, one with a planner certificate from another CA, and one on plain
    TCP are refused at connect; a peer without a certificate opens, but its command and resume never
    reach the bridge."""
    bridge, join = served
    planner = join("planner")
    planner.wait_for_state()
    port = deployment
    make_certificates("other", ["planner"])  # CN planner, but another CA
    shipped = Path("configs/zenoh/planner.json5").read_text()
    Path("impostor.json5").write_text(shipped.replace("configs/zenoh/certs/planner", "other/planner"))

    def config(name: str, mode: str, endpoint: str) -> str:
        conf = {
            "mode": mode,
            "connect": {"endpoints": [endpoint]},
            "listen": {"endpoints": []},
            "scouting": {"multicast": {"enabled": False}},
            "transport": {"link": {"tls": {"root_ca_certificate": "configs/zenoh/certs/ca.pem"}}},
        }
        Path(name).write_text(json.dumps(conf))
        return name

    for refused in (
        config("nocert.json5", "client", f"tls/127.0.0.1:{port}"),
        "impostor.json5",
        config("tcp.json5", "client", f"tcp/127.0.0.1:{port}"),
    ):
        with pytest.raises(TransportError, match="cannot open"):
            open_session(refused)
    peer = Bus(open_session(config("peer.json5", "peer", f"tls/127.0.0.1:{port}")))
    try:
        peer.publisher("command").put(plan_from(planner, SPEC.q_ready + 0.1))
        peer.publisher("arm_control").put(ArmCommand(t=0.0, command="estop", reason="intruder"))
        time.sleep(0.5)
    finally:
        peer.session.close()
    assert bridge.commands_received == 0 and bridge.controls_received == 0
    assert planner.status.mode == "hold"
