"""`ttbot` commands of the robots family: `ttbot bench robot`, `ttbot bridge`."""

from __future__ import annotations

import argparse
import json
from typing import Any


def register(sub: argparse._SubParsersAction, bench: argparse._SubParsersAction) -> None:
    """Add this family's commands to `sub` and its benchmarks to `bench`."""
    p = bench.add_parser("robot", help="Pinocchio timings, MuJoCo swing tracking, torque needs, reach")
    p.add_argument("--robot", default="kr6", help="robot name (default kr6)")
    p.add_argument("--n", type=int, default=20000, help="calls per Pinocchio timing (default 20000)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p.set_defaults(func=_bench_robot)
    register_bridge(sub)


def _bench_robot(args: argparse.Namespace) -> int:
    import robots
    from robots import bench
    from sim.world import build_world
    from ttbot.errors import InputError

    if args.n < 1:
        raise InputError(f"--n must be >= 1, got {args.n}")
    spec = robots.load(args.robot)
    out: dict[str, Any] = {
        "robot": spec.name,
        "joints": list(spec.joint_names),
        "pinocchio": bench.pinocchio_timings(spec, n=args.n),
        "swing": bench.swing_tracking(spec, build_world(robot=spec)),
        "torque_needs": bench.torque_needs(spec),
        "hitting_region_coverage": bench.coverage(spec),
    }
    if args.json:
        print(json.dumps(out))
        return 0
    pt, sw, tn, cov = out["pinocchio"], out["swing"], out["torque_needs"], out["hitting_region_coverage"]
    print(f"robot {spec.name}: joints {', '.join(spec.joint_names)}")
    print(
        f"pinocchio: FK (all frames) {pt['fk_us']:.2f} us, racket Jacobian {pt['jacobian_us']:.2f} us, "
        f"RNEA {pt['rnea_us']:.2f} us per call"
    )
    print(
        f"swing {sw['duration_s']:.3f} s ready -> hit, peak speed / limit {sw['peak_speed_fraction']}, "
        f"tracked at 1 kHz in MuJoCo:"
    )
    print(f"  RMS joint error [mrad] {sw['rms_error_mrad']}")
    print(f"  max joint error [mrad] {sw['max_error_mrad']}")
    print(f"  peak torque [N m] {sw['peak_torque_Nm']}, saturated steps {sw['saturated_steps']}")
    print(f"  simulation speed {sw['real_time_factor']:.1f} x real time (driver + physics)")
    print(f"torque needed over 200 limit swings [N m] {tn['peak_torque_Nm']} (limits {tn['tau_max_Nm']})")
    print(
        f"hitting region {cov['region_lo_m']}..{cov['region_hi_m']} m reached by the racket centre: "
        f"{100 * cov['fraction']:.1f} % of {cov['cell_m']} m cells"
    )
    return 0


def register_bridge(sub: argparse._SubParsersAction) -> None:
    """Add `ttbot bridge`."""
    p = sub.add_parser("bridge", help="serve a MuJoCo arm as a robot on Zenoh (the hardware-bridge protocol)")
    p.add_argument("--robot", default="kr6", help="robot name (default kr6)")
    p.add_argument("--prefix", default="tt", help="key-expression prefix (default tt)")
    p.add_argument("--listen", action="append", default=[], help="loopback endpoint to listen on")
    p.add_argument("--connect", action="append", default=[], help="loopback endpoint to connect to")
    p.add_argument(
        "--zenoh-config", default="", help="Zenoh JSON5 config file (overrides --listen/--connect)"
    )
    p.add_argument("--state-rate", type=float, default=500.0, help="joint-state rate [Hz] (default 500)")
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds (default: run)")
    p.set_defaults(func=_bridge)


def _bridge(args: argparse.Namespace) -> int:
    import threading

    import robots
    from ttbot.nodes.bridge import Bridge
    from ttbot.nodes.bridge_checker import BridgeConfig
    from ttbot.transport import Bus, open_session

    spec = robots.load(args.robot)
    listen = args.listen or ["tcp/127.0.0.1:7447"]
    session = open_session(args.zenoh_config or None, listen=listen, connect=args.connect)
    try:
        bus = Bus(session, prefix=args.prefix)
        bridge = Bridge(spec, bus, BridgeConfig(state_rate_hz=args.state_rate))
        where = args.zenoh_config or ", ".join(listen)
        print(f"bridge: {spec.name} on {where}, keys {bus.key('command')}, {bus.key('state')}", flush=True)
        stop = threading.Event()
        try:
            bridge.run(stop, duration_s=args.duration)
        except KeyboardInterrupt:
            stop.set()
        print(f"bridge: stopped at t = {bridge.world.t:.3f} s, {bridge.published_states} states published")
    finally:
        session.close()
    return 0
