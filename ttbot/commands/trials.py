"""`ttbot trials` (the closed loop's statistics) and `ttbot run NODE` (one node on a Zenoh network)."""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from pathlib import Path
from typing import Any

from prediction.modes import MODES as PREDICTORS
from sim.camera_modes import MODES as CAMERA_MODES
from ttbot.errors import InputError
from ttbot.nodes.names import NODE_NAMES

EXIT_INCOMPLETE = 3  # `ttbot trials`: a node died or failed; the finished trials are reported


def _xy(text: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected X,Y in metres, got {text!r}") from exc
    return (x, y)


def register(sub: argparse._SubParsersAction, bench: argparse._SubParsersAction) -> None:
    """Add `ttbot trials` and `ttbot run`."""
    p = sub.add_parser("trials", help="closed-loop hit trials in MuJoCo over Zenoh, with their statistics")
    _add_play_options(p)
    _add_world_options(p)
    _add_output_options(p)
    p.set_defaults(func=_trials)
    _add_run(sub)


def _add_play_options(p: argparse.ArgumentParser) -> None:
    """`ttbot trials`: which balls, played by which robot, cameras and predictor, where, and the report."""
    p.add_argument("--n", type=int, default=100, help="number of incoming balls (default 100)")
    p.add_argument("--seed", type=int, default=0)
    src = p.add_mutually_exclusive_group()
    src.add_argument("--distribution", default="amateur", help="launcher distribution (default amateur)")
    src.add_argument("--balls", default="", help="a ball file (JSON Lines); its first N balls are played")
    p.add_argument("--robot", default="kr6")
    p.add_argument(
        "--rig",
        default="",
        help="camera rig file (default: the bundled full_table rig, a stereo pair over each half; "
        "perception/rigs/default.yaml is the robot's pair alone)",
    )
    p.add_argument("--camera-mode", default="drawn", choices=CAMERA_MODES)
    p.add_argument("--predictor", default="hybrid", choices=PREDICTORS)
    p.add_argument("--target", type=_xy, default=(0.9, 0.0), help="landing target X,Y [m] (default 0.9,0)")
    p.add_argument("--workers", type=int, default=1, help="worker processes, each with its own sessions")
    p.add_argument("--processes", action="store_true", help="run each node as its own OS process")
    p.add_argument("--zenoh-config", default="", help="Zenoh JSON5 config file (default: loopback only)")
    p.add_argument("--prefix", default="tt", help="key-expression prefix (default tt)")
    p.add_argument(
        "--report", default="", help="write the JSON, a per-trial CSV and PNG plots to this folder"
    )


def _add_world_options(p: argparse.ArgumentParser) -> None:
    """`ttbot trials`: the ball's spread, the faults injected, and real time instead of lockstep."""
    p.add_argument(
        "--ball-spread",
        action="store_true",
        help="draw each trial's ball from the identified ball's spread of lift and restitution "
        "(default: the mean ball)",
    )
    p.add_argument(
        "--fault",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="inject a fault (repeatable): frame_drop=P (each camera image lost with probability P), "
        "blind=S (one camera blind for S seconds of the approach), outliers=P (a false ball in place "
        "of the ball), delay=MS (extra perception latency up to MS, per frame; lockstep only), "
        "torque_noise=F (motor torques disturbed by F of their limits), loss=P (each network message of "
        "the rig and the arm lost with probability P), restart=NODE (perception, predictor or planner "
        "stopped and started anew once per trial; node threads in lockstep); see sim/faults.py",
    )
    p.add_argument(
        "--realtime",
        action="store_true",
        help="play at wall-clock pace: the world never waits for a node, the nodes run free (newest "
        "frames, prediction and arm state); outcomes then depend on this machine's timing "
        "(default: lockstep, deterministic)",
    )


def _add_output_options(p: argparse.ArgumentParser) -> None:
    """`ttbot trials`: the video, the recording, the live view, and the JSON on stdout."""
    p.add_argument("--video", default="", help="render the trials from a broadcast camera to this MP4 file")
    p.add_argument(
        "--record",
        default="",
        metavar="DIR",
        help="record every Zenoh message, the ground truth and Foxglove's scene views into "
        "DIR/trials-w<worker>.mcap (one file per worker, every trial in it)",
    )
    p.add_argument(
        "--live",
        action="store_true",
        help="serve the trials to the Foxglove app as they run (WebSocket on 127.0.0.1:--live-port)",
    )
    p.add_argument(
        "--live-port", type=int, default=8765, help="the live server's port (default 8765, 0: any)"
    )
    p.add_argument(
        "--record-images",
        action="store_true",
        help="keep every camera frame's images in the recorded FrameSets, as they crossed Zenoh (drawn: "
        "~280 MB a trial; default: left out, every Nth frame as a JPEG)",
    )
    p.add_argument(
        "--image-every",
        type=int,
        default=10,
        help="record / serve every Nth camera frame as an image (default 10)",
    )
    p.add_argument("--json", action="store_true", help="print the statistics as one JSON object, last line")


def _add_run(sub: argparse._SubParsersAction) -> None:
    """Add `ttbot run NODE`."""
    r = sub.add_parser("run", help="run one node against a Zenoh network")
    r.add_argument("node", choices=NODE_NAMES)
    r.add_argument(
        "--node-config",
        default="",
        help="node settings (a JSON file, or - for stdin, as `ttbot trials` does)",
    )
    r.add_argument("--connect", action="append", default=[], help="loopback endpoint to connect to")
    r.add_argument("--zenoh-config", default="", help="Zenoh JSON5 config file (overrides --connect)")
    r.add_argument("--prefix", default="", help="key-expression prefix (default: the node config's, or tt)")
    r.add_argument("--rig", default="", help="rig file (perception)")
    r.add_argument("--robot", default="", help="robot name (planner)")
    r.add_argument("--predictor", default="", choices=("", *PREDICTORS))
    r.add_argument(
        "--free",
        action="store_true",
        help="free-running (real cameras, a real arm): newest data only, no lockstep",
    )
    r.add_argument(
        "--parent",
        type=int,
        default=0,
        metavar="PID",
        help="the process that started this node (`ttbot trials` sets it): the node dies with it (Linux)",
    )
    r.set_defaults(func=_run_node)


def check_output_folder(folder: str, option: str = "--report") -> None:
    """Refuse an output folder (`option`'s) that cannot be made or written in, before any trial runs."""
    path = Path(folder)
    existing = next(p for p in (path, *path.parents) if p.exists())
    if not existing.is_dir():
        raise InputError(f"{option} {folder}: {existing} is a file; name a folder (made if missing)")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise InputError(f"{option} {folder}: cannot write in {existing}")


def _trials(args: argparse.Namespace) -> int:
    from sim.faults import Faults
    from ttbot.trials import TrialsConfig, run_trials

    if args.report:
        check_output_folder(args.report)
    config = TrialsConfig(
        n=args.n,
        seed=args.seed,
        distribution=args.distribution,
        balls=args.balls,
        robot=args.robot,
        rig=args.rig,
        camera_mode=args.camera_mode,
        predictor=args.predictor,
        target=args.target,
        workers=args.workers,
        processes=args.processes,
        zenoh_config=args.zenoh_config,
        prefix=args.prefix,
        ball_spread=args.ball_spread,
        realtime=args.realtime,
        faults=Faults.parse(args.fault),
        record=args.record,
        live=args.live,
        live_port=args.live_port,
        image_every=args.image_every,
        record_images=args.record_images,
    )
    if args.video:  # the trials are played once, in this process, and filmed
        from ttbot.video import record_video

        result = record_video(config, args.video)
        print(f"wrote {args.video}", file=sys.stderr)
    else:
        result = run_trials(config, progress=True)
    from ttbot.report import print_table, write_report

    print_table(result.summary)
    if args.report:
        write_report(result, args.report)
        print(f"report written to {args.report}/", file=sys.stderr)
    if args.json:
        print(json.dumps(result.summary))
    s = result.summary
    if s.get("incomplete"):  # a node died or failed: what was finished is reported above
        print(
            f"ttbot: error: {s['n']} of {s['n_planned']} trials played: {s['incomplete_reason']}",
            file=sys.stderr,
        )
        return EXIT_INCOMPLETE
    return 0


def _run_node(args: argparse.Namespace) -> int:
    """Serve one node until the simulator says "shutdown" (or Ctrl-C); exit 1 if the node failed."""
    import threading
    import time
    from dataclasses import replace

    from ttbot.messages import Heartbeat
    from ttbot.nodes.config import NodeConfig
    from ttbot.nodes.group import make_node
    from ttbot.transport import Bus, open_session
    from ttbot.workers import die_with_parent

    if args.parent:
        die_with_parent(args.parent)
    if args.node_config == "-":
        config = NodeConfig.from_json(sys.stdin.read(), "--node-config - (stdin)")
    else:
        config = NodeConfig.from_file(args.node_config) if args.node_config else NodeConfig()
    overrides = {
        k: v
        for k, v in (
            ("prefix", args.prefix),
            ("rig", args.rig),
            ("robot", args.robot),
            ("predictor", args.predictor),
        )
        if v
    }
    config = replace(config, **overrides, free=args.free or config.free)
    session = open_session(args.zenoh_config or None, connect=args.connect)
    try:
        bus = Bus(session, prefix=config.prefix, loss=config.loss_model())
        node = make_node(args.node, bus, config)
        stop = threading.Event()
        control = bus.queue("heartbeat", Heartbeat)
        worker = threading.Thread(target=_serve, args=(node, stop), daemon=True)
        worker.start()
        try:
            while worker.is_alive():
                hb = control.get(timeout=0.2)
                if hb is not None and hb.node == "sim" and hb.status == "shutdown":
                    break
        finally:  # the node's threads stop before its session closes (Ctrl-C included)
            stop.set()
            worker.join(timeout=5)
        summary = json.dumps(bus.summary())
        bus.publisher("heartbeat").put(Heartbeat(t=0.0, node=args.node, seq=0, status=f"counts {summary}"))
        time.sleep(0.3)  # let the last message leave before the session closes
    finally:
        session.close()
    return 1 if node.errors else 0


def _serve(node: Any, stop: Any) -> None:
    """`node.run(stop)` in the node's thread. A failed step is logged (and heartbeated) by the node itself;
    anything else that ends it is logged here; either way `node.errors` counts it, for the exit code."""
    errors = node.errors
    try:
        node.run(stop)
    except Exception:
        if node.errors == errors:
            node.errors += 1
            logging.getLogger("ttbot.nodes").exception("%s: stopped", node.name)
