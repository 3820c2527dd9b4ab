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
PRIORS = ("none", "finetune", "mixed")
REAL_LR, REAL_INPUT_NOISE = 3e-4, 0.3  # training on real tracks: a small data set
DEFAULT_PRIOR = "none"  # real tracks only won on the validation tracks (the card of the shipped weights)
MAX_HORIZON_S = 10.0  # rollout's longest flight [s]; a ball thrown up from the table at 20 m/s lands in 2.5 s


def register(sub: argparse._SubParsersAction, bench: argparse._SubParsersAction) -> None:
    """Add this family's commands to `sub` and its benchmarks to `bench`."""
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

    p = sub.add_parser(
        "train",
        help="train the dual LSTM on simulated flights, or on recorded tracks (--tracks), sim as the prior",
    )
    p.add_argument(
        "--out", required=True, help="weights file to write (a FILE.json card is written beside it)"
    )
    p.add_argument("--steps", type=int, default=10_000, help="optimiser steps per network (default 10000)")
    p.add_argument("--seed", type=int, default=0, help="data and training seed (default 0)")
    p.add_argument("--n-train", type=int, default=800, help="simulated training flights (default 800)")
    p.add_argument(
        "--n-val", type=int, default=150, help="simulated held-out validation flights (default 150)"
    )
    p.add_argument("--distribution", default="amateur", help="launcher distribution (default amateur)")
    p.add_argument("--cache", default="", help="dataset cache folder (default: the temp dir)")
    p.add_argument(
        "--tracks",
        default="",
        metavar="FILE",
        help="train on recorded tracks (JSON Lines, as `eval-prediction --tracks`): their training split, "
        "early-stopped on and scored on the validation split of `ttbot identify` (a fifth by hash of "
        "'line N'); the card holds physics vs hybrid on it",
    )
    p.add_argument(
        "--prior",
        choices=PRIORS,
        default=DEFAULT_PRIOR,
        help="with --tracks: 'none' (real tracks only), 'finetune' (pre-train on --n-train simulated "
        "flights, or start from --init, then fine-tune on the tracks) or 'mixed' (simulated and real "
        f"examples together, --real-share of each batch real) (default {DEFAULT_PRIOR})",
    )
    p.add_argument(
        "--init",
        default="",
        metavar="WEIGHTS",
        help="with --tracks --prior finetune: start from these weights instead of pre-training; with "
        "--networks bounce: the flight and ablation networks to keep",
    )
    p.add_argument(
        "--networks",
        choices=("both", "bounce"),
        default="both",
        help="with --tracks: train the flight and the bounce network ('both', default), or keep --init's "
        "flight network and train only a new bounce network behind it ('bounce'; with --prior mixed "
        "on simulated and real bounces together)",
    )
    p.add_argument(
        "--real-share",
        type=float,
        default=0.5,
        help="with --prior mixed: the real examples' share of each batch (default 0.5)",
    )
    p.add_argument("--lr", type=float, default=0.0, help="learning rate (default 3e-3; on --tracks 3e-4)")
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


def _datasets(distribution: str, n: int, seed: int, cache: str = "", randomised: bool = True):  # type: ignore[no-untyped-def]
    from sim.dataset import DatasetConfig, RandomisationConfig, generate_cached

    rand = RandomisationConfig() if randomised else None
    return generate_cached(
        DatasetConfig(distribution=distribution, n=n, seed=seed, randomise=rand), cache or None
    )


class _Bars:
    """tqdm progress bars on stderr, one per network trained in turn."""

    def __init__(self, steps: int) -> None:
        self.steps = steps
        self.bars: dict = {}

    def __call__(self, name: str, step: int, loss: float) -> None:
        from tqdm import tqdm

        if name not in self.bars:
            self.close()
            self.bars[name] = tqdm(total=self.steps, desc=f"{name:6s}", unit="step", file=sys.stderr)
        self.bars[name].update(1)
        if step % 200 == 0:
            self.bars[name].set_postfix(loss=f"{loss:.3f}")

    def close(self) -> None:
        for b in self.bars.values():
            b.close()


def _sim_data(args: argparse.Namespace, rate_hz: float = 0.0, jitter_s: float = 0.0):  # type: ignore[no-untyped-def]
    """The simulated training and validation flights of `--n-train` / `--n-val` / `--seed`; observed at
    `rate_hz` (0: the noise model's default) with Gaussian stamp jitter of `jitter_s` [s] (seeded)."""
    from dataclasses import replace

    import numpy as np

    from sim.dataset import DatasetConfig, NoiseConfig, RandomisationConfig, generate_cached

    train_seed, val_seed = TRAIN_SEED_BASE + args.seed, VAL_SEED_BASE + args.seed
    print(f"flying {args.n_train} + {args.n_val} balls in MuJoCo ...", file=sys.stderr)
    noise = NoiseConfig(rate_hz=rate_hz) if rate_hz > 0 else NoiseConfig()
    out = []
    for n, seed in ((args.n_train, train_seed), (args.n_val, val_seed)):
        cfg = DatasetConfig(
            distribution=args.distribution, n=n, seed=seed, noise=noise, randomise=RandomisationConfig()
        )
        flights = generate_cached(cfg, args.cache or None)
        if jitter_s > 0:
            rng = np.random.default_rng([seed, 11])
            flights = [replace(f, obs_t=f.obs_t + rng.normal(0.0, jitter_s, f.obs_t.shape)) for f in flights]
        out.append(flights)
    return out[0], out[1]


def _sim_card(
    args: argparse.Namespace, n_ex: int, n_exv: int, rate_hz: float = 0.0, jitter_s: float = 0.0
) -> dict:
    from dataclasses import asdict

    from sim.dataset import DatasetConfig, NoiseConfig

    noise = NoiseConfig(rate_hz=rate_hz) if rate_hz > 0 else NoiseConfig()
    data_cfg = DatasetConfig(
        distribution=args.distribution, n=args.n_train, seed=TRAIN_SEED_BASE + args.seed, noise=noise
    )
    return {
        "distribution": args.distribution,
        "train_flights": args.n_train,
        "val_flights": args.n_val,
        "train_seed": TRAIN_SEED_BASE + args.seed,
        "val_seed": VAL_SEED_BASE + args.seed,
        "noise": asdict(data_cfg.noise),
        **({"stamp_jitter_std_s": jitter_s} if jitter_s > 0 else {}),
        "randomise": asdict(data_cfg.randomise) if data_cfg.randomise else None,
        "train_examples": n_ex,
        "val_examples": n_exv,
    }


def _train(args: argparse.Namespace) -> int:
    import hashlib
    from dataclasses import asdict

    import torch

    from prediction import evaluate, lstm, train_loop
    from prediction import train as tr
    from prediction.estimator import EstimatorConfig

    _check_count("--steps", args.steps)
    _check_count("--n-train", args.n_train)
    _check_count("--n-val", args.n_val)
    if args.tracks:
        return _train_tracks(args)
    t0 = time.perf_counter()
    torch.set_num_threads(1)
    train_flights, val_flights = _sim_data(args)
    est_cfg = EstimatorConfig()
    ex, exv = tr.extract(train_flights, est_cfg), tr.extract(val_flights, est_cfg)
    cfg = tr.TrainConfig(steps=args.steps, seed=args.seed, **({"lr": args.lr} if args.lr > 0 else {}))
    bars = _Bars(cfg.steps)
    model, metrics = train_loop.train_all(ex, exv, cfg, est_cfg, progress=bars)
    bars.close()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    lstm.save(model, str(out))
    val_eval = evaluate.summary(evaluate.errors(val_flights, model))
    card = {
        "file": out.name,
        "sha256": hashlib.sha256(out.read_bytes()).hexdigest(),
        "command": f"ttbot train --out {out.name} --steps {args.steps} --seed {args.seed} "
        f"--n-train {args.n_train} --n-val {args.n_val} --distribution {args.distribution}"
        + (f" --lr {args.lr}" if args.lr > 0 else ""),
        "data": _sim_card(args, len(ex), len(exv)),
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


SHIP_TARGETS = {
    "hybrid_100ms_mm_max": 20.0,
    "hybrid_300ms_mm_max": 50.0,
    "hybrid_over_physics_300ms_max": 0.8,
}


def ship_check(summary: dict) -> dict:
    """DESIGN.md's ship rule on a `track_eval.summary` of the validation tracks: the networks ship only
    where the hybrid's median error is below the physics model's at every lead; and the targets."""
    from prediction import track_eval

    phys, hyb = summary["physics"], summary["hybrid"]
    leads = [str(x) for x in track_eval.LEADS_MS]
    known = all(phys[k] is not None and hyb[k] is not None for k in leads)
    beats = known and all(hyb[k] < phys[k] for k in leads)
    met = {
        "hybrid_100ms_mm_max": known and hyb["100"] <= SHIP_TARGETS["hybrid_100ms_mm_max"],
        "hybrid_300ms_mm_max": known and hyb["300"] <= SHIP_TARGETS["hybrid_300ms_mm_max"],
        "hybrid_over_physics_300ms_max": known
        and hyb["300"] <= SHIP_TARGETS["hybrid_over_physics_300ms_max"] * phys["300"],
    }
    return {
        "rule": "ship only where the hybrid's median error on the validation tracks is below the physics "
        "model's at 100, 200 and 300 ms lead",
        "hybrid_beats_physics": beats,
        "targets": SHIP_TARGETS,
        "targets_met": met,
        "hybrid_over_physics": {k: round(hyb[k] / phys[k], 3) if known and phys[k] else None for k in leads},
    }


def _rig_timing(tracks) -> tuple[float, float]:  # type: ignore[no-untyped-def]
    """The tracks' frame rate [Hz] (rounded) and stamp jitter (robust standard deviation) [s]."""
    import numpy as np

    from prediction.identify import robust_std
    from prediction.identify_data import regular_times

    gaps, jit = [], []
    for t in tracks:
        if len(t.t) >= 3:
            reg = regular_times(t.t)
            gaps.append(np.diff(reg))
            jit.append(t.t - reg)
    rate = round(1.0 / float(np.median(np.concatenate(gaps)))) if gaps else 0.0
    return float(rate), round(robust_std(np.concatenate(jit)), 5) if jit else 0.0


def _sim_check(args: argparse.Namespace, model) -> dict:  # type: ignore[no-untyped-def]
    """Physics, ablation and hybrid on the simulated held-out flights of `--n-val` / `--seed` (the sim
    training's validation flights, `evaluate.summary`): what the networks do in the simulated world,
    whose ball is the physics model itself. {"error": ...} if the simulator fails (the weights are
    written already)."""
    from prediction import evaluate

    try:
        flights = _datasets(args.distribution, args.n_val, VAL_SEED_BASE + args.seed, args.cache)
        return evaluate.summary(evaluate.errors(flights, model))
    except Exception as exc:  # noqa: BLE001 - a broken simulator must not lose a finished training run
        print(f"warning: the simulated check failed: {exc!r}", file=sys.stderr)
        return {"error": repr(exc)[:300]}


def _train_tracks(args: argparse.Namespace) -> int:
    """`ttbot train --tracks FILE`: the networks trained on real recorded tracks (module
    `prediction.real_flights`), with a simulated prior (`--prior`)."""
    import hashlib
    from dataclasses import asdict

    import numpy as np
    import torch

    from prediction import lstm, real_flights, track_eval, train_loop
    from prediction import train as tr
    from prediction.estimator import EstimatorConfig
    from prediction.predictor import card as weights_card
    from prediction.predictor import load_networks
    from ttbot.errors import InputError

    if args.networks == "bounce" and not args.init:
        raise InputError("--networks bounce keeps the flight network of --init WEIGHTS: give --init")
    if args.init and args.prior != "finetune" and args.networks != "bounce":
        raise InputError("--init is for --prior finetune or --networks bounce")
    if not 0.0 < args.real_share <= 1.0:
        raise InputError(f"--real-share must be in (0, 1], got {args.real_share}")
    t0 = time.perf_counter()
    torch.set_num_threads(1)
    tracks = track_eval.read_tracks(args.tracks)  # every line validated before anything runs
    is_val = real_flights.validation_mask(tracks)
    train_tracks = [t for t, v in zip(tracks, is_val, strict=True) if not v]
    val_tracks = [t for t, v in zip(tracks, is_val, strict=True) if v]
    if not train_tracks or not val_tracks:
        raise InputError(
            f"{args.tracks}: {len(train_tracks)} training and {len(val_tracks)} validation tracks; "
            "training needs both (the validation split is a fifth of the tracks by hash)"
        )
    print(f"{len(train_tracks)} training and {len(val_tracks)} validation tracks ...", file=sys.stderr)
    # the training split and its mirror image (y -> -y), the validation split as recorded
    f_train = real_flights.flights(train_tracks + [real_flights.mirrored(t) for t in train_tracks])
    f_val = real_flights.flights(val_tracks)
    est_cfg = EstimatorConfig()
    try:
        ex = tr.extract(f_train, est_cfg, every=1, leads=True)
        exv = tr.extract(f_val, est_cfg, every=1)
    except ValueError as exc:
        raise InputError(f"{args.tracks}: {exc}") from exc
    cfg = tr.TrainConfig(
        steps=args.steps, seed=args.seed, lr=args.lr if args.lr > 0 else REAL_LR, every=1,
        val_every=max(args.steps // 20, 1), input_noise=REAL_INPUT_NOISE,
    )  # fmt: skip
    bars = _Bars(cfg.steps)
    prior: dict = {"kind": args.prior}
    init, weight, train_ex = None, None, ex
    if args.init:
        init, version = load_networks(args.init)
        prior |= {"init": Path(args.init).name, "version": version, "card": weights_card(args.init)}
    sim_prior = args.prior == "mixed" or (args.prior == "finetune" and not args.init)  # flies sim flights
    if sim_prior:
        rate_hz, jitter_s = _rig_timing(train_tracks)
        sim_train, sim_val = _sim_data(args, rate_hz, jitter_s)
        sx, sxv = tr.extract(sim_train, est_cfg, leads=args.prior == "mixed"), tr.extract(sim_val, est_cfg)
        prior["sim"] = _sim_card(args, len(sx), len(sxv), rate_hz, jitter_s)
        if args.prior == "finetune":
            sim_cfg = tr.TrainConfig(steps=args.steps, seed=args.seed)
            print("pre-training on the simulated flights ...", file=sys.stderr)
            init, prior["metrics"] = train_loop.train_all(sx, sxv, sim_cfg, est_cfg, progress=bars)
            bars.close()
            bars = _Bars(cfg.steps)
            prior["training"] = asdict(sim_cfg)
        else:
            train_ex = tr.concat([sx, ex])
            share = args.real_share
            weight = np.concatenate(
                [np.full(len(sx), (1 - share) / len(sx)), np.full(len(ex), share / len(ex))]
            )
            prior["real_share"] = share
    print(f"training on {len(train_ex)} examples ({len(ex)} real) ...", file=sys.stderr)
    model, metrics = train_loop.train_all(
        train_ex, exv, cfg, est_cfg, progress=bars, init=init, weight=weight, train_pure=init is None,
        zero_head=init is None, val_metric=track_eval.track_metric(val_tracks),
        train_flight=args.networks == "both",
    )  # fmt: skip
    bars.close()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    lstm.save(model, str(out))
    print("scoring physics and hybrid on the tracks ...", file=sys.stderr)
    val_summary = track_eval.summary(track_eval.score(val_tracks, model), val_tracks)
    train_summary = track_eval.summary(track_eval.score(train_tracks, model), train_tracks)
    print(f"scoring physics and hybrid on {args.n_val} simulated held-out flights ...", file=sys.stderr)
    sim_check = _sim_check(args, model)
    command = f"ttbot train --tracks {Path(args.tracks).name} --out {out.name} --prior {args.prior} "
    command += f"--steps {args.steps} --seed {args.seed}"
    if args.init:
        command += f" --init {Path(args.init).name}"
    if args.networks != "both":
        command += f" --networks {args.networks}"
    if sim_prior:
        command += f" --n-train {args.n_train}"
    command += f" --n-val {args.n_val} --distribution {args.distribution}"
    if args.prior == "mixed":
        command += f" --real-share {args.real_share}"
    if args.lr > 0:
        command += f" --lr {args.lr}"
    ship = ship_check(val_summary)
    card = {
        "file": out.name,
        "sha256": hashlib.sha256(out.read_bytes()).hexdigest(),
        "command": command,
        "data": {
            "tracks": {
                "file": Path(args.tracks).name,
                "sha256": hashlib.sha256(Path(args.tracks).read_bytes()).hexdigest(),
                "split": "validation where prediction.identify.split(['line N', ...]) holds (sha256 of "
                "'line N' < 0.2: the split `ttbot identify` makes), N the track's line in the file",
                "tracks_train": len(train_tracks),
                "tracks_val": len(val_tracks),
                "val_lines": [t.source_line for t in val_tracks],
                "flights_train_with_mirrored": len(f_train),
                "flights_val": len(f_val),
                "mirrored": "each training track also mirrored in y = 0 (prediction.real_flights.mirrored)",
                "train_examples": len(ex),
                "val_examples": len(exv),
                "train_bounce_examples": len(ex.bounce_idx),
                "val_bounce_examples": len(exv.bounce_idx),
                "targets": "flight network: the recorded track's positions 20-300 ms ahead against the "
                "physics model's from the filter state (prediction.train.lead_targets); bounce network: "
                "the recorded bounce's time and centre and the rebound velocity the model needs "
                "(prediction.real_flights)",
            },
            "prior": prior,
            # the simulated flights: training ones only with a simulated prior; the check flights always
            "train_seed": prior.get("sim", {}).get("train_seed"),
            "val_seed": VAL_SEED_BASE + args.seed,
            "sim_check": f"{args.n_val} simulated '{args.distribution}' flights of seed "
            f"{VAL_SEED_BASE + args.seed} in randomised worlds at the simulator's observation rate "
            "(val_median_error_mm)",
        },
        "networks": asdict(lstm.LSTMConfig()),
        "training": asdict(cfg),
        "metrics": metrics,
        "val_tracks_error_mm": val_summary,
        "val_median_error_mm": sim_check,
        "train_tracks_error_mm": train_summary,
        "ship": ship,
        "torch": torch.__version__,
        "seconds": round(time.perf_counter() - t0, 1),
    }
    out.with_suffix(".json").write_text(json.dumps(card, indent=2) + "\n")
    figures = {k: val_summary[k] for k in ("physics", "hybrid", "phases")}
    print(
        json.dumps(
            {"out": str(out), "val_tracks_error_mm": figures, "ship": ship, "seconds": card["seconds"]}
        )
    )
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
