"""`ttbot` commands of the prediction family: rollout, train, eval-prediction, bench predict.

Data seeds: training flights use seed 100000 + S and validation flights 200000 + S (`ttbot train
--seed S`), both in randomised worlds; `ttbot eval-prediction --seed S` flies seed 900000 + S, so
held-out flights never share a seed with the training data, in the default world (the one
`ttbot trials` plays in) or, with `--randomised`, in worlds drawn like the training data's.
`ttbot eval-prediction --tracks FILE` scores physics and hybrid on recorded tracks instead
(`prediction.track_eval`).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

TRAIN_SEED_BASE, VAL_SEED_BASE, EVAL_SEED_BASE = 100_000, 200_000, 900_000


def register(sub: argparse._SubParsersAction, bench: argparse._SubParsersAction) -> None:
    """Add this family's commands to `sub` and its benchmarks to `bench`."""
    p = sub.add_parser("rollout", help="the physics model's first table bounce for each ball of a ball file")
    p.add_argument("--balls", required=True, help="ball file (JSON Lines, DESIGN.md 'Ball files')")
    p.add_argument("--horizon", type=float, default=3.0, help="longest flight [s] (default 3)")
    p.add_argument("--json", action="store_true", help="one JSON object per input line")
    p.set_defaults(func=_rollout)

    p = sub.add_parser("train", help="generate simulated flights and train the dual LSTM")
    p.add_argument(
        "--out", required=True, help="weights file to write (a FILE.json card is written beside it)"
    )
    p.add_argument("--steps", type=int, default=10_000, help="optimiser steps per network (default 10000)")
    p.add_argument("--seed", type=int, default=0, help="data and training seed (default 0)")
    p.add_argument("--n-train", type=int, default=800, help="training flights (default 800)")
    p.add_argument("--n-val", type=int, default=150, help="held-out validation flights (default 150)")
    p.add_argument("--distribution", default="amateur", help="launcher distribution (default amateur)")
    p.add_argument("--cache", default="", help="dataset cache folder (default: the temp dir)")
    p.set_defaults(func=_train)

    p = sub.add_parser(
        "eval-prediction",
        help="median hit-time error at 100/200/300 ms lead, per predictor (or on recorded tracks: --tracks)",
    )
    p.add_argument(
        "--tracks",
        default="",
        metavar="FILE",
        help="score physics and hybrid on recorded ball tracks (JSON Lines of "
        '{"t": [...], "pos": [[x, y, z], ...], "spin": [wx, wy, wz]?}) instead of simulated flights: '
        "error at t + 100/200/300 ms after each observation from the 8th on, and the spin estimate's "
        "error; --n, --seed, --distribution and --randomised are then ignored",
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

    p = bench.add_parser("predict", help="per-observation update latency of the predictor, batch 1")
    p.add_argument("--flights", type=int, default=5, help="held-out flights to stream (default 5)")
    p.add_argument("--weights", default="", help="weights file (default: the shipped ones)")
    p.set_defaults(func=_bench)


def _check_count(name: str, n: int, lo: int = 1) -> None:
    from ttbot.errors import InputError

    if n < lo:
        raise InputError(f"{name} must be >= {lo}, got {n}")


def _rollout(args: argparse.Namespace) -> int:
    import numpy as np

    from prediction.physics import rollout
    from sim.ballfile import read_balls
    from ttbot.errors import InputError

    if not (math.isfinite(args.horizon) and args.horizon > 0):
        raise InputError(f"--horizon must be a positive number of seconds, got {args.horizon}")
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


def _datasets(distribution: str, n: int, seed: int, cache: str = "", randomised: bool = True):  # type: ignore[no-untyped-def]
    from sim.dataset import DatasetConfig, RandomisationConfig, generate_cached

    rand = RandomisationConfig() if randomised else None
    return generate_cached(
        DatasetConfig(distribution=distribution, n=n, seed=seed, randomise=rand), cache or None
    )


def _train(args: argparse.Namespace) -> int:
    import hashlib
    from dataclasses import asdict

    import torch
    from tqdm import tqdm

    from prediction import evaluate, lstm
    from prediction import train as tr
    from prediction.estimator import EstimatorConfig
    from sim.dataset import DatasetConfig

    _check_count("--steps", args.steps)
    _check_count("--n-train", args.n_train)
    _check_count("--n-val", args.n_val)
    t0 = time.perf_counter()
    torch.set_num_threads(1)
    train_seed, val_seed = TRAIN_SEED_BASE + args.seed, VAL_SEED_BASE + args.seed
    print(f"flying {args.n_train} + {args.n_val} balls in MuJoCo ...", file=sys.stderr)
    train_flights = _datasets(args.distribution, args.n_train, train_seed, args.cache)
    val_flights = _datasets(args.distribution, args.n_val, val_seed, args.cache)
    est_cfg = EstimatorConfig()
    ex, exv = tr.extract(train_flights, est_cfg), tr.extract(val_flights, est_cfg)
    cfg = tr.TrainConfig(steps=args.steps, seed=args.seed)
    bars: dict[str, tqdm] = {}

    def progress(name: str, step: int, loss: float) -> None:
        if name not in bars:
            for b in bars.values():
                b.close()
            bars[name] = tqdm(total=cfg.steps, desc=f"{name:6s}", unit="step", file=sys.stderr)
        bars[name].update(1)
        if step % 200 == 0:
            bars[name].set_postfix(loss=f"{loss:.3f}")

    model, metrics = tr.train_all(ex, exv, cfg, est_cfg, progress=progress)
    for b in bars.values():
        b.close()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    lstm.save(model, str(out))
    val_eval = evaluate.summary(evaluate.errors(val_flights, model))
    data_cfg = DatasetConfig(distribution=args.distribution, n=args.n_train, seed=train_seed)
    card = {
        "file": out.name,
        "sha256": hashlib.sha256(out.read_bytes()).hexdigest(),
        "command": f"ttbot train --out {out.name} --steps {args.steps} --seed {args.seed} "
        f"--n-train {args.n_train} --n-val {args.n_val} --distribution {args.distribution}",
        "data": {
            "distribution": args.distribution,
            "train_flights": args.n_train,
            "val_flights": args.n_val,
            "train_seed": train_seed,
            "val_seed": val_seed,
            "noise": asdict(data_cfg.noise),
            "randomise": asdict(data_cfg.randomise) if data_cfg.randomise else None,
            "train_examples": len(ex),
            "val_examples": len(exv),
        },
        "networks": asdict(lstm.LSTMConfig()),
        "training": asdict(cfg),
        "metrics": metrics,
        "val_median_error_mm": val_eval,
        "torch": torch.__version__,
        "seconds": round(time.perf_counter() - t0, 1),
    }
    out.with_suffix(".json").write_text(json.dumps(card, indent=2) + "\n")
    print(json.dumps({"out": str(out), "val_median_error_mm": val_eval, "seconds": card["seconds"]}))
    return 0


def _eval(args: argparse.Namespace) -> int:
    if args.tracks:
        return _eval_tracks(args)
    from prediction import evaluate
    from prediction.predictor import PredictorConfig, load_networks

    _check_count("--n", args.n)
    networks, version = load_networks(args.weights)
    flights = _datasets(args.distribution, args.n, EVAL_SEED_BASE + args.seed, randomised=args.randomised)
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
    tracks = track_eval.read_tracks(args.tracks)  # every line validated before anything runs
    networks, version = load_networks(args.weights)
    scores = track_eval.score(tracks, networks, PredictorConfig(weights=args.weights))
    result = {
        **track_eval.summary(scores, tracks),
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
    print(f"{n} recorded track{'s' if n != 1 else ''} from {args.tracks}")
    print(f"{result['tracks_with_bounce']} with a recorded bounce, {result['tracks_with_spin']} with spin")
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
    print(f"{result['seconds']} s")
    return 0


def _bench(args: argparse.Namespace) -> int:
    import numpy as np

    from prediction.predictor import MODES, Predictor, PredictorConfig, load_networks

    _check_count("--flights", args.flights)
    networks, version = load_networks(args.weights)
    flights = _datasets("amateur", args.flights, EVAL_SEED_BASE + 12345, randomised=False)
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
