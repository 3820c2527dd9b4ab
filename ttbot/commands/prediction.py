"""`ttbot` commands of the prediction family: rollout, train, eval-prediction, bench predict.

`ttbot rollout` flies a ball file through the physics model; `ttbot train` is
`ttbot.commands.train`'s (and `train_tracks`' with `--tracks`); `ttbot eval-prediction` scores the
predictors on held-out simulated flights (their seeds: `ttbot.commands.prediction_data`) or, with
`--tracks FILE`, physics and hybrid on recorded tracks (`prediction.track_eval`); `ttbot bench
predict` times the predictor's update.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time

from ttbot.commands import train
from ttbot.commands.prediction_data import EVAL_SEED_BASE, check_count, datasets

MAX_HORIZON_S = 10.0  # rollout's longest flight [s]; a ball thrown up from the table at 20 m/s lands in 2.5 s


def register(sub: argparse._SubParsersAction, bench: argparse._SubParsersAction) -> None:
    """Add this family's commands to `sub` and its benchmarks to `bench`."""
    _add_rollout(sub)
    train.add_parser(sub)
    _add_eval(sub)
    _add_bench(bench)


def _add_rollout(sub: argparse._SubParsersAction) -> None:
    """Add `ttbot rollout` to `sub`."""
    p = sub.add_parser("rollout", help="the physics model's first table bounce for each ball of a ball file")
    p.add_argument("--balls", required=True, help="ball file (JSON Lines, DESIGN.md 'Ball files')")
    p.add_argument(
        "--horizon",
        type=float,
        default=3.0,
        help=f"longest flight [s] (default 3, at most {MAX_HORIZON_S:g})",
    )
    p.add_argument("--json", action="store_true", help="one JSON object per input line")
    p.set_defaults(func=_rollout)


def _add_eval(sub: argparse._SubParsersAction) -> None:
    """Add `ttbot eval-prediction` to `sub`."""
    p = sub.add_parser(
        "eval-prediction",
        help="median hit-time error at 100/200/300 ms lead, per predictor (or on recorded tracks: --tracks)",
    )
    p.add_argument(
        "--tracks",
        default="",
        metavar="FILE",
        help="score physics and hybrid on recorded ball tracks (JSON Lines of "
        '{"t": [...], "pos": [[x, y, z] or null, ...], "spin": [wx, wy, wz]?}; null: not seen) instead of '
        "simulated flights: error at t + 100/200/300 ms after each observation from the 8th on, and the "
        "spin estimate's error; --n, --seed, --distribution and --randomised are then ignored",
    )
    p.add_argument(
        "--every",
        type=int,
        default=1,
        metavar="K",
        help="with --tracks: observe every K-th sample, as a rig at 1/K of the tracks' rate (the truth from "
        "every sample; default 1)",
    )
    p.add_argument(
        "--held-out",
        action="store_true",
        help="with --tracks: only the tracks that `ttbot identify` and `ttbot train` hold out for validation "
        "(a fifth, by hash of 'line N'), the tracks the cards' and the README's held-out figures are on",
    )
    p.add_argument("--n", type=int, default=200, help="held-out flights (default 200; ignored with --tracks)")
    p.add_argument(
        "--seed", type=int, default=0, help="held-out seed (flies seed 900000 + S; ignored with --tracks)"
    )
    p.add_argument(
        "--distribution",
        default="amateur",
        help="launcher distribution (default amateur; ignored with --tracks)",
    )
    p.add_argument("--weights", default="", help="weights file (default: the shipped ones)")
    p.add_argument(
        "--randomised",
        action="store_true",
        help="fly in worlds drawn like the training data's (default: the default world of `ttbot trials`; "
        "ignored with --tracks)",
    )
    p.add_argument("--json", action="store_true", help="one JSON object (the last line of stdout)")
    p.set_defaults(func=_eval)


def _add_bench(bench: argparse._SubParsersAction) -> None:
    """Add `ttbot bench predict` to `bench`."""
    p = bench.add_parser("predict", help="per-observation update latency of the predictor, batch 1")
    p.add_argument("--flights", type=int, default=5, help="held-out flights to stream (default 5)")
    p.add_argument("--weights", default="", help="weights file (default: the shipped ones)")
    p.set_defaults(func=_bench)


def _rollout(args: argparse.Namespace) -> int:
    import numpy as np

    from prediction.physics import rollout
    from sim.ballfile import read_balls
    from ttbot.errors import InputError

    if not 0 < args.horizon <= MAX_HORIZON_S:
        raise InputError(f"--horizon {args.horizon}: must be in (0, {MAX_HORIZON_S:g}] s")
    balls = read_balls(args.balls)
    if not balls:
        return 0
    r = rollout(
        np.array([b.pos for b in balls]),
        np.array([b.vel for b in balls]),
        np.array([b.spin for b in balls]),
        duration_s=args.horizon,
    )
    for i in range(len(balls)):
        if math.isfinite(r.bounce_t[i]):
            rec: dict = {
                "bounce_t": round(float(r.bounce_t[i]), 6),
                "bounce_pos": [round(float(v), 6) for v in r.bounce_pos[i]],
            }
        elif math.isfinite(r.dead_t[i]):
            rec = {"bounce_t": None, "reason": "the ball reaches the floor without touching the table"}
        else:
            rec = {"bounce_t": None, "reason": f"no table contact within {args.horizon} s"}
        if args.json:
            print(json.dumps(rec))
        elif rec["bounce_t"] is None:
            print(f"{i + 1:4d}  no bounce: {rec['reason']}")
        else:
            x, y, z = rec["bounce_pos"]
            print(f"{i + 1:4d}  bounce t = {rec['bounce_t']:.4f} s, centre ({x:+.4f}, {y:+.4f}, {z:+.4f}) m")
    return 0


def _eval(args: argparse.Namespace) -> int:
    if args.tracks:
        return _eval_tracks(args)
    if args.every != 1 or args.held_out:
        from ttbot.errors import InputError

        raise InputError("--every and --held-out choose among recorded tracks: give --tracks FILE")
    from prediction import evaluate
    from prediction.predictor import PredictorConfig, load_networks

    check_count("--n", args.n)
    networks, version = load_networks(args.weights)
    flights = datasets(args.distribution, args.n, EVAL_SEED_BASE + args.seed, randomised=args.randomised)
    errs = evaluate.errors(flights, networks, PredictorConfig(weights=args.weights))
    summ = evaluate.summary(errs)
    scored = len(errs["physics"][evaluate.LEADS_MS[-1]])
    result = {"n": args.n, **summ}
    if args.json:
        print(json.dumps(result))
    else:
        world = "randomised worlds" if args.randomised else "the default world"
        seed = EVAL_SEED_BASE + args.seed
        print(f"{args.n} held-out '{args.distribution}' flights in {world} (seed {seed})")
        print(f"{scored} scored at 300 ms lead")
        print(f"networks {version}")
        print("median error at the hit time [mm]")
        print(f"{'lead':>8s} " + " ".join(f"{m:>9s}" for m in summ))
        for lead in evaluate.LEADS_MS:
            print(f"{lead:>5d} ms " + " ".join(f"{summ[m][str(lead)]:9.1f}" for m in summ))
    return 0


def _eval_tracks(args: argparse.Namespace) -> int:
    from prediction import track_eval
    from prediction.predictor import PredictorConfig, load_networks

    t0 = time.perf_counter()
    check_count("--every", args.every)
    tracks = track_eval.read_tracks(args.tracks)  # every line validated before anything runs
    if args.held_out:
        from prediction.real_flights import validation_mask

        tracks = [tr for tr, val in zip(tracks, validation_mask(tracks), strict=True) if val]
    networks, version = load_networks(args.weights)
    scores = track_eval.score(tracks, networks, PredictorConfig(weights=args.weights), every=args.every)
    result = {
        **track_eval.summary(scores, tracks),
        "every": args.every,
        "held_out": args.held_out,
        "networks": version,
        "seconds": round(time.perf_counter() - t0, 1),
    }
    if args.json:
        print(json.dumps(result))
        return 0

    def mm(v: float | None) -> str:
        return f"{v:9.1f}" if v is not None else f"{'-':>9s}"

    modes = track_eval.MODES
    n = result["n"]
    which = " held out" if args.held_out else ""
    rate = f", 1 sample in {args.every} observed" if args.every > 1 else ""
    print(f"{n}{which} recorded track{'s' if n != 1 else ''} from {args.tracks}{rate}")
    print(
        f"{result['tracks_with_bounce']} with a recorded bounce, {result['tracks_with_spin']} with spin, "
        f"{result['samples_not_seen']} samples not seen (null)"
    )
    print(f"networks {version}")
    print("error at t + lead after each observation from the 8th on [mm], median (p90)")
    print(f"{'lead':>8s} " + " ".join(f"{m:>19s}" for m in modes) + "  comparisons")
    for lead in (str(x) for x in track_eval.LEADS_MS):
        cells = " ".join(f"{mm(result[m][lead])} ({mm(result[m + '_p90'][lead])})" for m in modes)
        print(f"{lead:>5s} ms {cells}  {result['comparisons'][lead]:11d}")
    for ph in track_eval.PHASES:
        print(f"{ph.replace('_', ' ')}, median [mm]")
        for lead in (str(x) for x in track_eval.LEADS_MS):
            cells = " ".join(f"{mm(result['phases'][ph][m][lead]):>19s}" for m in modes)
            print(f"{lead:>5s} ms {cells}  {result['phase_comparisons'][ph][lead]:11d}")
    spin = result["spin_error_rad_s_median"]
    if spin is None:
        print("spin error: no track with a measured spin was compared")
    else:
        p90 = result["spin_error_rad_s_p90"]
        print(f"spin error {spin:.1f} rad/s median, {p90:.1f} p90 ({result['spin_comparisons']} comparisons)")
        across, along = (
            result["spin_error_across_velocity_rad_s_median"],
            result["measured_spin_along_velocity_rad_s_median"],
        )
        print(
            f"  across the velocity {across:.1f} rad/s median; the measured spin along the velocity, "
            f"which no flight curve shows: {along:.1f} rad/s median"
        )
    print(f"{result['seconds']} s")
    return 0


def _bench(args: argparse.Namespace) -> int:
    import numpy as np

    from prediction.modes import MODES
    from prediction.predictor import Predictor, PredictorConfig, load_networks

    check_count("--flights", args.flights)
    networks, version = load_networks(args.weights)
    flights = datasets("amateur", args.flights, EVAL_SEED_BASE + 12345, randomised=False)
    load = os.getloadavg()[0]
    print(f"per-update latency, batch 1, one torch thread; networks {version}")
    print(f"{os.cpu_count()} CPUs, 1-minute load average {load:.2f} (other processes lengthen the tail)")
    for mode in MODES:
        pred = Predictor(PredictorConfig(mode=mode), networks=networks)
        lat = []
        for f in flights:
            pred.reset()
            for i, (t, z) in enumerate(zip(f.obs_t, f.obs_xyz, strict=True)):
                a = time.perf_counter()
                pred.update(float(t), i, z)
                lat.append(time.perf_counter() - a)
        ms = np.array(lat) * 1000
        p50, p99 = np.percentile(ms, 50), np.percentile(ms, 99)
        print(f"{mode:8s} updates {len(ms):5d}  p50 {p50:.3f} ms  p99 {p99:.3f} ms  max {ms.max():.3f} ms")
    return 0
