"""`ttbot` commands of the perception family: `calibrate`, `eval-perception`, `bench perception`."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Any

from ttbot.errors import InputError


def register(sub: argparse._SubParsersAction, bench: argparse._SubParsersAction) -> None:
    """Add this family's commands to `sub` and its benchmarks to `bench`."""
    p = sub.add_parser(
        "calibrate",
        help="stereo calibration from checkerboard image pairs (left*.png|jpg, right*.png|jpg)",
        description="Intrinsics per camera and the stereo extrinsics from checkerboard image pairs; "
        "prints the RMS reprojection error per camera and for the pair and writes a rig file.",
    )
    p.add_argument("--images", required=True, help="folder of left*.png|jpg and right*.png|jpg images")
    p.add_argument("--board", required=True, help="inner corners COLSxROWS, e.g. 9x6")
    p.add_argument("--square", required=True, type=float, help="square size [m]")
    p.add_argument("--out", required=True, help="rig YAML file to write")
    p.add_argument(
        "--trigger-hz", type=float, default=200.0, help="the cameras' trigger rate [Hz] (default 200)"
    )
    p.set_defaults(func=_calibrate)

    e = sub.add_parser(
        "eval-perception",
        help="fly launcher balls through synthetic cameras and the tracker; print the errors",
        description="Flies N balls of a launcher distribution through the rig's synthetic cameras "
        "and the real tracker and prints detection and 3D-error figures (one JSON object with --json).",
    )
    e.add_argument("--mode", choices=("projected", "drawn", "rendered"), default="drawn")
    e.add_argument("--n", type=int, default=10, help="number of balls (default 10)")
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--rig", default=None, help="rig YAML file (default: the bundled default rig)")
    e.add_argument(
        "--fusion", choices=("covariance", "depth"), default=None, help="the tracker's fusion rule"
    )
    e.add_argument(
        "--tracker-config", default=None, help="TrackerConfig file (TOML/YAML: HSV range, noise...)"
    )
    e.add_argument("--distribution", default="amateur", help="launcher distribution (default amateur)")
    e.add_argument("--json", action="store_true", help="print one JSON object")
    e.set_defaults(func=_eval)

    b = bench.add_parser(
        "perception", help="detection time per frame (full, ROI) and stereo pairs per second"
    )
    b.add_argument("--frames", type=int, default=300, help="frames per measurement (default 300)")
    b.add_argument("--rig", default=None, help="rig YAML file (default: the bundled default rig)")
    b.set_defaults(func=_bench)


def _rig(path: str | None) -> Any:
    from perception.rig import load_rig

    return load_rig(path)


def _check_rig_out(path: str) -> None:
    """`--out` names a rig file that can be written: .yaml or .yml, in an existing folder."""
    out = Path(path)
    if out.suffix not in (".yaml", ".yml"):
        raise InputError(f"--out {path}: a rig file ends in .yaml or .yml")
    if not out.parent.is_dir():
        raise InputError(f"--out {path}: there is no folder {out.parent}")


def _calibrate(args: argparse.Namespace) -> int:
    from perception.calibration import calibrate_folder, parse_board
    from perception.rig import Rig, save_rig

    _check_rig_out(args.out)
    cols, rows = parse_board(args.board)
    res = calibrate_folder(args.images, cols, rows, args.square)
    rig = Rig(cameras=res.rig.cameras, pairs=res.rig.pairs, trigger_hz=args.trigger_hz)
    for name in ("left", "right"):
        c = rig.camera(name)
        print(
            f"{name}: RMS {res.rms_px[name]:.3f} px  fx {c.K[0, 0]:.2f} fy {c.K[1, 1]:.2f} "
            f"cx {c.K[0, 2]:.2f} cy {c.K[1, 2]:.2f} [px]"
        )
    print(f"stereo pair: RMS {res.rms_px['stereo']:.3f} px  baseline {1000 * res.baseline_m:.2f} mm")
    print(f"views used: {len(res.views)}, board tilts spread over {res.tilt_spread_deg:.1f} deg")
    for s in res.skipped:
        print(f"skipped {s}")
    comment = (
        f"Calibrated by `ttbot calibrate` from {len(res.views)} image pairs of {args.images}\n"
        f"RMS reprojection error: left {res.rms_px['left']:.3f} px, right {res.rms_px['right']:.3f} px, "
        f"stereo {res.rms_px['stereo']:.3f} px. The left camera is the world origin."
    )
    if res.warning:
        print(f"ttbot: warning: {res.warning}", file=sys.stderr)
        comment += f"\nWarning: {res.warning}"
    save_rig(rig, args.out, comment)
    print(f"wrote {args.out}")
    return 0


def _eval(args: argparse.Namespace) -> int:
    import cv2

    from perception.tracker import TrackerConfig
    from sim.perception_eval import evaluate, launcher_flights
    from ttbot.config import load

    cv2.setNumThreads(1)
    if args.n < 1:
        raise InputError(f"--n {args.n}: must be >= 1")
    rig = _rig(args.rig)
    flights = launcher_flights(args.n, args.seed, args.distribution, 1.0 / rig.trigger_hz)
    t0 = time.perf_counter()
    config = load(TrackerConfig, args.tracker_config) if args.tracker_config else TrackerConfig()
    if args.fusion:
        config = dataclasses.replace(config, fusion=args.fusion)
    out = evaluate(rig, args.mode, flights, args.seed, config)
    out["rig"] = args.rig or "default"
    out["wall_s"] = round(time.perf_counter() - t0, 2)
    if args.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k}: {v}")
    return 0


def _bench(args: argparse.Namespace) -> int:
    import cv2
    import numpy as np

    from perception.detector import BallDetector
    from perception.tracker import Tracker
    from sim.cameras import SyntheticCameras

    cv2.setNumThreads(1)
    rig = _rig(args.rig)  # it has a stereo pair: load_rig checks
    a, b = rig.pairs[0]
    cams = SyntheticCameras(rig, "drawn", seed=0)
    # a ball crossing the robot's half, 8 m/s, drawn in advance: only the perception is timed
    n = max(10, args.frames)
    ts = np.arange(n) / rig.trigger_hz
    p0, v = (
        np.array([-0.1, 0.3, 0.3]),
        np.array([-1.2 / (n / rig.trigger_hz), -0.6 / (n / rig.trigger_hz), 0.0]),
    )
    frames = [cams.frames(float(t), p0 + v * t, np.array([-8.0, 0.0, 0.0])) for t in ts]
    truth = [cams.truth(p0 + v * t) for t in ts]
    bgs = cams.backgrounds()

    det = BallDetector(name=a)
    det.set_background(bgs[a])
    t0 = time.perf_counter()
    for f in frames:
        det.detect(f[a])
    full_ms = 1000 * (time.perf_counter() - t0) / n
    det = BallDetector(name=a)
    det.set_background(bgs[a])
    t0 = time.perf_counter()
    for f, tr in zip(frames, truth, strict=True):
        det.detect(f[a], tr[a])
    roi_ms = 1000 * (time.perf_counter() - t0) / n

    tracker = Tracker(rig)
    for name, bg in bgs.items():
        tracker.detectors[name].set_background(bg)
    found = 0
    t0 = time.perf_counter()
    for k, (t, f) in enumerate(zip(ts, frames, strict=True)):
        found += tracker.process(float(t), k, {a: f[a], b: f[b]}) is not None
    pairs_per_s = n / (time.perf_counter() - t0)
    tracker.reset()
    t0 = time.perf_counter()
    for k, (t, f) in enumerate(zip(ts, frames, strict=True)):
        tracker.reset()
        tracker.process(float(t), k, {a: f[a], b: f[b]})
    full_pairs_per_s = n / (time.perf_counter() - t0)
    w, h = rig.camera(a).width, rig.camera(a).height
    print(f"perception bench, one core (cv2.setNumThreads(1)), {w}x{h} frames, {n} frames per figure")
    print(f"detection, full frame: {full_ms:.3f} ms/frame")
    print(f"detection, ROI {2 * det.config.roi_half_px + 1} px: {roi_ms:.3f} ms/frame")
    print(f"tracker, stereo pairs with ROI tracking: {pairs_per_s:.0f} pairs/s ({found}/{n} observed)")
    print(f"tracker, stereo pairs with full-frame search: {full_pairs_per_s:.0f} pairs/s")
    return 0
