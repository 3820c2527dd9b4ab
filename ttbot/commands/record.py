"""`ttbot record` (a live Zenoh network into MCAP), `ttbot replay` (MCAP back onto Zenoh), `ttbot view`."""

from __future__ import annotations

import argparse
import sys

from ttbot.errors import InputError


def register(sub: argparse._SubParsersAction, bench: argparse._SubParsersAction) -> None:
    """Add `ttbot record`, `ttbot replay` and `ttbot view`."""
    _add_record(sub)
    _add_replay(sub)
    _add_view(sub)


def _add_record(sub: argparse._SubParsersAction) -> None:
    """`ttbot record`: its options (keys, output, duration [s], images, live server, Zenoh)."""
    r = sub.add_parser("record", help="record a Zenoh network (a rig, an arm) into an MCAP file")
    r.add_argument("--keys", default="tt/**", help="Zenoh key expression to record (default tt/**)")
    r.add_argument("--out", default="", help="MCAP file to write (replaced if it exists)")
    r.add_argument(
        "--duration", type=float, default=None, help="stop after this many seconds (default: Ctrl-C)"
    )
    r.add_argument("--robot", default="kr6", help="the arm whose link frames /tf shows (default kr6)")
    r.add_argument(
        "--image-every", type=int, default=10, help="every Nth camera frame as an image (default 10)"
    )
    r.add_argument(
        "--raw-images",
        action="store_true",
        help="keep the camera images in the recorded FrameSets (default: left out, every Nth as a JPEG)",
    )
    r.add_argument("--live", action="store_true", help="also serve the Foxglove channels on 127.0.0.1")
    r.add_argument(
        "--live-port", type=int, default=8765, help="the live server's port (default 8765, 0: any)"
    )
    r.add_argument("--connect", action="append", default=[], help="loopback endpoint to connect to")
    r.add_argument("--zenoh-config", default="", help="Zenoh JSON5 config file (overrides --connect)")
    r.set_defaults(func=_record)


def _add_replay(sub: argparse._SubParsersAction) -> None:
    """`ttbot replay`: its options (file, speed, excluded keys, nodes to wait for, Zenoh)."""
    p = sub.add_parser(
        "replay", help="put a recording's Zenoh messages back on their keys, with their timing"
    )
    p.add_argument("file", help="an MCAP recording (ttbot trials --record, ttbot record)")
    p.add_argument("--speed", type=float, default=1.0, help="playback speed (default 1; inf: no pauses)")
    p.add_argument(
        "--exclude",
        action="append",
        default=[],
        metavar="KEYEXPR",
        help="do not replay keys that intersect this key expression (repeatable): what the node under "
        "test publishes itself, e.g. tt/arm/command",
    )
    p.add_argument(
        "--wait-for",
        action="append",
        default=[],
        metavar="NODE",
        help="wait until this node says ready on <prefix>/heartbeat before replaying (repeatable)",
    )
    p.add_argument("--prefix", default="tt", help="key-expression prefix of --wait-for (default tt)")
    p.add_argument("--timeout", type=float, default=60.0, help="the longest --wait-for wait [s] (default 60)")
    p.add_argument(
        "--listen", action="append", default=[], help="loopback endpoint (default tcp/127.0.0.1:7447)"
    )
    p.add_argument("--connect", action="append", default=[], help="loopback endpoint to connect to")
    p.add_argument(
        "--zenoh-config", default="", help="Zenoh JSON5 config file (overrides --listen/--connect)"
    )
    p.set_defaults(func=_replay)


def _add_view(sub: argparse._SubParsersAction) -> None:
    """`ttbot view`: a recording, the PNG to write and the trial."""
    v = sub.add_parser("view", help="draw a recorded trial (matplotlib: 3D and side view) into a PNG")
    v.add_argument("file", help="an MCAP recording of `ttbot trials --record`")
    v.add_argument("--out", required=True, help="PNG file to write")
    v.add_argument("--trial", type=int, default=None, help="trial number (default: the first recorded)")
    v.set_defaults(func=_view)


def _record(args: argparse.Namespace) -> int:
    import threading

    from ttbot.recording import Recorder, RecorderConfig

    if not (args.out or args.live):
        raise InputError("ttbot record: nowhere to record to; give --out FILE.mcap, --live, or both")
    config = RecorderConfig(
        keys=args.keys,
        out=args.out,
        live=args.live,
        live_port=args.live_port,
        robot=args.robot,
        image_every=args.image_every,
        raw_images=args.raw_images,
        settle_s=0.0,
    )
    with Recorder(config, zenoh_config=args.zenoh_config or None, connect=args.connect) as recorder:
        print(f"record: {args.keys} -> {args.out or 'live only'}; Ctrl-C stops", file=sys.stderr, flush=True)
        try:
            threading.Event().wait(args.duration)
        except KeyboardInterrupt:
            pass
    total = sum(recorder.counts.values())
    print(f"record: {total} messages on {len(recorder.counts)} keys", file=sys.stderr)
    return 0


def _replay(args: argparse.Namespace) -> int:
    from ttbot.recording.replay import replay, wait_for_nodes
    from ttbot.transport import open_session

    listen = args.listen or ["tcp/127.0.0.1:7447"]
    session = open_session(args.zenoh_config or None, listen=listen, connect=args.connect)
    try:
        where = args.zenoh_config or ", ".join(listen)
        print(f"replay: {args.file} on {where}", file=sys.stderr, flush=True)
        wait_for_nodes(session, args.prefix, args.wait_for, args.timeout)
        counts = replay(args.file, session, speed=args.speed, exclude=args.exclude)
    finally:
        session.close()
    print(f"replay: {sum(counts.values())} messages on {len(counts)} keys", file=sys.stderr)
    return 0


def _view(args: argparse.Namespace) -> int:
    from ttbot.recording.view import load_trial, plot_trial

    path = plot_trial(load_trial(args.file, args.trial), args.out)
    print(f"wrote {path}", file=sys.stderr)
    return 0
