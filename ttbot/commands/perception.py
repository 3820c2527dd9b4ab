"""`ttbot` commands of the perception family: `calibrate`, `eval-perception`, `detect`, `track`,
`bench perception`; `detect` and `track` run on recorded footage (`perception.offline`)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

from ttbot.errors import InputError

DETECT_DOC = """Runs the ball detector on recorded frames in order (image files, a folder of images in
natural order, a glob pattern or one video), searching around the last detections while it sees the
ball. Prints one line per frame (with --json: one JSON object per frame, then {"summary": ...}) and a
summary; with --labels, the detection rate, false-positive frames and pixel errors against your ground
truth. Not yet measured on real camera images."""
TRACK_DOC = """The offline path from a real rig's recordings to `ttbot eval-prediction --tracks` and
`ttbot identify --tracks`: each camera's synchronised frames (a folder, a glob pattern or a video, all
with the same frame count) go through the tracker, each detector on its scene's median background; the
observations are cut into flights at gaps of more than 3 frame periods and each flight of >= 10
observations is one line of the tracks file (times from its first observation, "t0" its time in the
recording). The rig must be registered to the table. `identify` fits only tracks with a measured spin:
add "spin": [wx, wy, wz] [rad/s] to a line where you measured it. Not yet measured on real camera
images."""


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

    _register_offline(sub)

    b = bench.add_parser(
        "perception", help="detection time per frame (full, ROI) and stereo pairs per second"
    )
    b.add_argument("--frames", type=int, default=300, help="frames per measurement (default 300)")
    b.add_argument("--rig", default=None, help="rig YAML file (default: the bundled default rig)")
    b.set_defaults(func=_bench)


def _register_offline(sub: argparse._SubParsersAction) -> None:
    help_ = "run the ball detector on your own images or video; print each frame's detections"
    d = sub.add_parser("detect", help=help_, description=DETECT_DOC)
    d.add_argument("inputs", nargs="+", metavar="INPUT", help="image files, a folder, a pattern or a video")
    d.add_argument(
        "--background",
        default=None,
        metavar="median|first|none|FILE",
        help="the empty scene: the median of 25 frames spread over the sequence (default with >= 3 "
        "frames), the first frame, none (colour alone: the default for 1-2 frames) or an image file",
    )
    d.add_argument(
        "--annotate", default=None, metavar="DIR", help="write each frame, detections drawn, as PNG"
    )
    d.add_argument(
        "--labels",
        default=None,
        metavar="FILE",
        help='ground truth: JSON Lines {"image": NAME_OR_INDEX, "u": px, "v": px} ("u": null: no ball) '
        "or CSV image,u,v; a best detection within max(3 px, its radius) of the label is a hit",
    )
    d.set_defaults(func=_detect)
    _common_options(d)
    _register_track(sub)


def _register_track(sub: argparse._SubParsersAction) -> None:
    help_ = "recorded stereo footage to a tracks file for eval-prediction / identify --tracks"
    t = sub.add_parser("track", help=help_, description=TRACK_DOC)
    t.add_argument("--rig", required=True, help="rig YAML file (`ttbot calibrate`, registered to the table)")
    t.add_argument(
        "--camera",
        action="append",
        required=True,
        metavar="NAME=INPUT",
        help="a rig camera and its frames (a folder, a pattern or a video); once per camera",
    )
    when = t.add_mutually_exclusive_group(required=True)
    when.add_argument("--rate", type=float, default=None, metavar="HZ", help="the frames' rate [Hz]")
    when.add_argument("--times", default=None, metavar="FILE", help="each frame's time [s], one a line")
    t.add_argument("--out", default=None, metavar="FILE", help="tracks file to write (JSON Lines)")
    t.set_defaults(func=_track)
    _common_options(t)


def _common_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--ball",
        choices=("orange", "white"),
        default=None,
        help="the ball's colour range (default: the --tracker-config file's, else orange)",
    )
    p.add_argument(
        "--tracker-config",
        default=None,
        metavar="FILE",
        help="TrackerConfig file (TOML/YAML: HSV range, radii...)",
    )
    p.add_argument("--json", action="store_true", help="print JSON (detect: one object per line)")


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


def _tracker_config(args: argparse.Namespace) -> Any:
    """The --tracker-config file's TrackerConfig (or the default), with the --ball colour if given."""
    from perception.detector import with_ball_colour
    from perception.tracker import TrackerConfig
    from ttbot.config import load

    config = load(TrackerConfig, args.tracker_config) if args.tracker_config else TrackerConfig()
    if args.ball:
        config = dataclasses.replace(config, detector=with_ball_colour(config.detector, args.ball))
    return config


def _detect(args: argparse.Namespace) -> int:
    import cv2

    from perception.detector import BallDetector
    from perception.offline import annotate, detect_frames, read_labels, score
    from perception.sequence import SceneBackground, background_image, open_sequence

    config = _tracker_config(args).detector
    seq = open_sequence(args.inputs)
    labels = read_labels(args.labels, seq) if args.labels else {}
    out_dir = Path(args.annotate) if args.annotate else None
    if out_dir is not None and out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"--annotate {out_dir}: exists and is not a folder")
    bg = background_image(args.background or ("median" if len(seq) >= 3 else "none"), seq)
    if bg is None:
        config = dataclasses.replace(config, use_background=False)
    if seq.greyscale and config.hsv_low[1] > 0:
        print("ttbot: warning: greyscale frames have no colour: use --ball white", file=sys.stderr)
    detector = BallDetector(config, "camera")
    frames = []
    for found, img in detect_frames(seq, detector, SceneBackground(bg) if bg is not None else None):
        frames.append(found)
        print(json.dumps(found.as_dict()) if args.json else found.text())
        if out_dir is not None:
            out_dir.mkdir(parents=True, exist_ok=True)
            stem = "" if seq.files == [] else "_" + Path(found.name).stem
            path = out_dir / f"{found.index:06d}{stem}.png"
            if not cv2.imwrite(
                str(path), annotate(img, found, labels.get(found.index), found.index in labels)
            ):
                raise InputError(f"--annotate: cannot write {path}")
    seen = sum(bool(f.detections) for f in frames)
    summary: dict[str, Any] = {"frames": len(frames), "frames_with_detection": seen}
    if labels:
        summary.update(score(frames, labels))
    if args.json:
        print(json.dumps({"summary": summary}))
        return 0
    print(f"frames: {len(frames)}, with a detection: {seen} ({100 * seen / len(frames):.1f} %)")
    if labels:
        rate, med, p90 = (summary[k] for k in ("detection_rate", "median_px_error", "p90_px_error"))
        print(
            f"labels: {summary['labelled_frames']} frames, {summary['frames_with_ball']} with a ball; "
            f"detection rate {'-' if rate is None else f'{100 * rate:.1f} %'}, false-positive frames "
            f"{summary['false_positive_frames']}, pixel error median {med} px, p90 {p90} px"
        )
    return 0


def _track(args: argparse.Namespace) -> int:
    import numpy as np

    from perception import offline
    from perception.sequence import open_sequence
    from perception.tracker import Tracker

    config = _tracker_config(args)
    if args.out and not Path(args.out).parent.is_dir():
        raise InputError(f"--out {args.out}: there is no folder {Path(args.out).parent}")
    if args.rate is not None and not (math.isfinite(args.rate) and args.rate > 0):
        raise InputError(f"--rate {args.rate}: must be a frame rate > 0 [Hz]")
    rig = _rig(args.rig)
    sequences = {}
    for spec in args.camera:
        name, sep, src = spec.partition("=")
        if not sep or not name or not src:
            raise InputError(f"--camera {spec}: expected NAME=INPUT (a rig camera and its frames)")
        if name not in rig.names:
            raise InputError(f"--camera {spec}: the rig has no camera {name!r}; it has {list(rig.names)}")
        if name in sequences:
            raise InputError(f"--camera {name}: given twice")
        sequences[name] = open_sequence([src])
    n = len(next(iter(sequences.values())))
    times = offline.read_times(args.times, n) if args.times else np.arange(n) / args.rate
    period = float(np.median(np.diff(times))) if n > 1 else 1.0 / (args.rate or rig.trigger_hz)
    observations = [
        o for o in offline.track_frames(rig, Tracker(rig, config), sequences, times) if o is not None
    ]
    flights = offline.split_flights(observations, period)
    rows = [offline.flight_summary(f) for f in flights]
    kept = [f for f, r in zip(flights, rows, strict=True) if r["kept"]]
    if args.out:
        Path(args.out).write_text("".join(offline.track_line(f) + "\n" for f in kept))
    if args.json:
        print(json.dumps({"frames": n, "observations": len(observations), "flights": rows, "out": args.out}))
        return 0
    for i, r in enumerate(rows, start=1):
        print(
            f"flight {i}: {r['observations']} observations, {r['duration_s']:.3f} s from {r['t0']:.3f} s "
            f"(frames {r['frames'][0]}-{r['frames'][1]})" + ("" if r["kept"] else ": too short, dropped")
        )
    where = f"written to {args.out}" if args.out else "no --out: nothing written"
    print(
        f"frames: {n}, with an observation: {len(observations)}, flights: {len(flights)}, "
        f"kept (>= {offline.MIN_FLIGHT_OBSERVATIONS} observations): {len(kept)} ({where})"
    )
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
