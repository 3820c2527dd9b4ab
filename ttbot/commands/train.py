"""`ttbot train`: its options, and the run on simulated flights (the default).

With `--tracks FILE` the run is `ttbot.commands.train_tracks`'s, on recorded tracks. On simulated
flights, `run_sim` trains the dual LSTM on those of `--n-train` / `--n-val` / `--seed`
(`prediction_data.sim_data`) and writes the weights and their card (`train_output`), with the
held-out flights' median errors.
"""

from __future__ import annotations

import argparse
import json
import time

from ttbot.commands import train_tracks
from ttbot.commands.prediction_data import check_count, sim_card, sim_data
from ttbot.commands.train_output import Bars, save_weights, write_card

PRIORS = ("none", "finetune", "mixed")
DEFAULT_PRIOR = "none"  # real tracks only won on the validation tracks (the card of the shipped weights)


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add `ttbot train` to `sub`."""
    p = sub.add_parser(
        "train",
        help="train the dual LSTM on simulated flights, or on recorded tracks (--tracks), sim as the prior",
    )
    _run_options(p)
    _tracks_options(p)
    p.add_argument("--lr", type=float, default=0.0, help="learning rate (default 3e-3; on --tracks 3e-4)")
    p.set_defaults(func=_train)


def _run_options(p: argparse.ArgumentParser) -> None:
    """The options of every training run: the weights file, steps, seed and the simulated flights."""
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


def _tracks_options(p: argparse.ArgumentParser) -> None:
    """The options of training on recorded tracks (`--tracks`) and its prior."""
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


def _train(args: argparse.Namespace) -> int:
    """`ttbot train`: its counts checked, on recorded tracks with `--tracks`, else on simulated flights."""
    check_count("--steps", args.steps)
    check_count("--n-train", args.n_train)
    check_count("--n-val", args.n_val)
    if args.tracks:
        return train_tracks.run(args)
    return run_sim(args)


def run_sim(args: argparse.Namespace) -> int:
    """`ttbot train` on simulated flights (module doc)."""
    import torch

    from prediction import evaluate, train_loop
    from prediction import train as tr
    from prediction.estimator import EstimatorConfig

    t0 = time.perf_counter()
    torch.set_num_threads(1)
    train_flights, val_flights = sim_data(args)
    est_cfg = EstimatorConfig()
    ex, exv = tr.extract(train_flights, est_cfg), tr.extract(val_flights, est_cfg)
    cfg = tr.TrainConfig(steps=args.steps, seed=args.seed, **({"lr": args.lr} if args.lr > 0 else {}))
    bars = Bars(cfg.steps)
    model, metrics = train_loop.train_all(ex, exv, cfg, est_cfg, progress=bars)
    bars.close()
    out = save_weights(model, args.out)
    val_eval = evaluate.summary(evaluate.errors(val_flights, model))
    command = (
        f"ttbot train --out {out.name} --steps {args.steps} --seed {args.seed} "
        f"--n-train {args.n_train} --n-val {args.n_val} --distribution {args.distribution}"
        + (f" --lr {args.lr}" if args.lr > 0 else "")
    )
    data = sim_card(args, len(ex), len(exv))
    card = write_card(out, command, data, cfg, metrics, {"val_median_error_mm": val_eval}, t0)
    print(json.dumps({"out": str(out), "val_median_error_mm": val_eval, "seconds": card["seconds"]}))
    return 0
