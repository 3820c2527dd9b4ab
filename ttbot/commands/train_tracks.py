"""`ttbot train --tracks FILE`: the networks trained on real recorded tracks, with a simulated prior.

The tracks are split as `ttbot identify` splits them (`prediction.real_flights.validation_mask`);
the training split, with its mirror image, and the validation split become real flights
(`prediction.real_flights`) and their examples (`prediction.train.extract`, the flight network's in
position space). The prior (`--prior`): none, the networks pre-trained on simulated flights flown at
the tracks' frame rate and stamp jitter and then fine-tuned (or `--init`'s), or simulated and real
examples mixed in each batch (`--real-share`). Training early-stops on the validation tracks
(`prediction.track_eval.track_metric`); the card holds physics vs hybrid on both splits, the
simulated check and the ship rule (`ship_check`).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

from ttbot.commands.prediction_data import VAL_SEED_BASE, datasets, sim_card, sim_data
from ttbot.commands.train_output import Bars, save_weights, write_card

if TYPE_CHECKING:
    from numpy.typing import NDArray

    from prediction.estimator import EstimatorConfig
    from prediction.lstm import DualLSTM
    from prediction.real_flights import RealFlight
    from prediction.track_eval import RecordedTrack
    from prediction.train import Examples, TrainConfig

REAL_LR, REAL_INPUT_NOISE = 3e-4, 0.3  # training on real tracks: a small data set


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


def _rig_timing(tracks: list[RecordedTrack]) -> tuple[float, float]:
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


def _sim_check(args: argparse.Namespace, model: DualLSTM) -> dict:
    """Physics, ablation and hybrid on the simulated held-out flights of `--n-val` / `--seed` (the sim
    training's validation flights, `evaluate.summary`): what the networks do in the simulated world,
    whose ball is the physics model itself. {"error": ...} if the simulator fails (the weights are
    written already)."""
    from prediction import evaluate

    try:
        flights = datasets(args.distribution, args.n_val, VAL_SEED_BASE + args.seed, args.cache)
        return evaluate.summary(evaluate.errors(flights, model))
    except Exception as exc:  # noqa: BLE001 - a broken simulator must not lose a finished training run
        print(f"warning: the simulated check failed: {exc!r}", file=sys.stderr)
        return {"error": repr(exc)[:300]}


class _Real(NamedTuple):
    """The real flights (the training split with its mirror image, the validation split) and their
    examples (`prediction.train.Examples`)."""

    f_train: list[RealFlight]
    f_val: list[RealFlight]
    ex: Examples
    exv: Examples


class _Start(NamedTuple):
    """Where training on the tracks starts (`_prior`): the networks to fine-tune (None: new ones), the
    examples' sampling weights (None: uniform), the training examples, the card's "prior" entry
    and the progress bars."""

    init: DualLSTM | None
    weight: NDArray[Any] | None
    train_ex: Examples
    prior: dict[str, Any]
    bars: Bars


def run(args: argparse.Namespace) -> int:
    """`ttbot train --tracks FILE` (module doc); its counts checked already (`ttbot.commands.train`)."""
    import torch

    from prediction import track_eval, train_loop
    from prediction import train as tr
    from prediction.estimator import EstimatorConfig

    _check_options(args)
    t0 = time.perf_counter()
    torch.set_num_threads(1)
    train_tracks, val_tracks = _split(args.tracks)
    est_cfg = EstimatorConfig()
    real = _real_examples(args.tracks, train_tracks, val_tracks, est_cfg)
    cfg = tr.TrainConfig(
        steps=args.steps, seed=args.seed, lr=args.lr if args.lr > 0 else REAL_LR, every=1,
        val_every=max(args.steps // 20, 1), input_noise=REAL_INPUT_NOISE,
    )  # fmt: skip
    start = _prior(args, cfg, train_tracks, real.ex, est_cfg, Bars(cfg.steps))
    print(f"training on {len(start.train_ex)} examples ({len(real.ex)} real) ...", file=sys.stderr)
    model, metrics = train_loop.train_all(
        start.train_ex, real.exv, cfg, est_cfg, progress=start.bars, init=start.init, weight=start.weight,
        train_pure=start.init is None, zero_head=start.init is None,
        val_metric=track_eval.track_metric(val_tracks), train_flight=args.networks == "both",
    )  # fmt: skip
    start.bars.close()
    out = save_weights(model, args.out)
    figures = _figures(args, model, train_tracks, val_tracks)
    data = _data_card(args, train_tracks, val_tracks, real, start.prior)
    card = write_card(out, _command(args, out), data, cfg, metrics, figures, t0)
    val = {k: figures["val_tracks_error_mm"][k] for k in ("physics", "hybrid", "phases")}
    print(
        json.dumps(
            {"out": str(out), "val_tracks_error_mm": val, "ship": figures["ship"], "seconds": card["seconds"]}
        )
    )
    return 0


def _check_options(args: argparse.Namespace) -> None:
    """`InputError` for options that do not go together (`--init`, `--networks`) or out of range."""
    from ttbot.errors import InputError

    if args.networks == "bounce" and not args.init:
        raise InputError("--networks bounce keeps the flight network of --init WEIGHTS: give --init")
    if args.init and args.prior != "finetune" and args.networks != "bounce":
        raise InputError("--init is for --prior finetune or --networks bounce")
    if not 0.0 < args.real_share <= 1.0:
        raise InputError(f"--real-share must be in (0, 1], got {args.real_share}")


def _split(path: str) -> tuple[list[RecordedTrack], list[RecordedTrack]]:
    """The training and the validation tracks of the tracks file `path` (`real_flights.validation_mask`);
    `InputError` where either is empty."""
    from prediction import real_flights, track_eval
    from ttbot.errors import InputError

    tracks = track_eval.read_tracks(path)  # every line validated before anything runs
    is_val = real_flights.validation_mask(tracks)
    train_tracks = [t for t, v in zip(tracks, is_val, strict=True) if not v]
    val_tracks = [t for t, v in zip(tracks, is_val, strict=True) if v]
    if not train_tracks or not val_tracks:
        raise InputError(
            f"{path}: {len(train_tracks)} training and {len(val_tracks)} validation tracks; "
            "training needs both (the validation split is a fifth of the tracks by hash)"
        )
    print(f"{len(train_tracks)} training and {len(val_tracks)} validation tracks ...", file=sys.stderr)
    return train_tracks, val_tracks


def _real_examples(
    path: str, train_tracks: list[RecordedTrack], val_tracks: list[RecordedTrack], est_cfg: EstimatorConfig
) -> _Real:
    """The tracks' flights and examples (`_Real`); `InputError` (naming the file `path`) where a
    split gives none."""
    from prediction import real_flights
    from prediction import train as tr
    from ttbot.errors import InputError

    # the training split and its mirror image (y -> -y), each also at a half and a third of its rate;
    # the validation split as recorded
    f_train = real_flights.flights(train_tracks + [real_flights.mirrored(t) for t in train_tracks])
    f_train += [real_flights.thinned(f, k) for k in real_flights.THINNED for f in f_train]
    f_val = real_flights.flights(val_tracks)
    try:
        ex = tr.extract(f_train, est_cfg, every=1, leads=True)
        exv = tr.extract(f_val, est_cfg, every=1)
    except ValueError as exc:
        raise InputError(f"{path}: {exc}") from exc
    return _Real(f_train, f_val, ex, exv)


def _flies_sim(args: argparse.Namespace) -> bool:
    """Whether the prior flies simulated flights (`--prior mixed`, or `finetune` without `--init`)."""
    return args.prior == "mixed" or (args.prior == "finetune" and not args.init)


def _prior(
    args: argparse.Namespace,
    cfg: TrainConfig,
    train_tracks: list[RecordedTrack],
    ex: Examples,
    est_cfg: EstimatorConfig,
    bars: Bars,
) -> _Start:
    """Where training starts (`_Start`) with `--prior` and `--init`: `--init`'s networks; with a
    simulated prior, flights at the tracks' frame rate and stamp jitter (`_rig_timing`), on which
    the networks are pre-trained (`finetune`) or whose examples join the real ones `ex` (`mixed`, the
    real ones `--real-share` of each batch)."""
    from dataclasses import asdict

    import numpy as np

    from prediction import train as tr
    from prediction import train_loop
    from prediction.predictor import card as weights_card
    from prediction.predictor import load_networks

    prior: dict = {"kind": args.prior}
    init = None
    if args.init:
        init, version = load_networks(args.init)
        prior |= {"init": Path(args.init).name, "version": version, "card": weights_card(args.init)}
    if not _flies_sim(args):
        return _Start(init, None, ex, prior, bars)
    rate_hz, jitter_s = _rig_timing(train_tracks)
    sim_train, sim_val = sim_data(args, rate_hz, jitter_s)
    sx, sxv = tr.extract(sim_train, est_cfg, leads=args.prior == "mixed"), tr.extract(sim_val, est_cfg)
    prior["sim"] = sim_card(args, len(sx), len(sxv), rate_hz, jitter_s)
    if args.prior == "finetune":
        sim_cfg = tr.TrainConfig(steps=args.steps, seed=args.seed)
        print("pre-training on the simulated flights ...", file=sys.stderr)
        init, prior["metrics"] = train_loop.train_all(sx, sxv, sim_cfg, est_cfg, progress=bars)
        bars.close()
        prior["training"] = asdict(sim_cfg)
        return _Start(init, None, ex, prior, Bars(cfg.steps))
    share = args.real_share
    weight = np.concatenate([np.full(len(sx), (1 - share) / len(sx)), np.full(len(ex), share / len(ex))])
    prior["real_share"] = share
    return _Start(init, weight, tr.concat([sx, ex]), prior, bars)


def _figures(
    args: argparse.Namespace,
    model: DualLSTM,
    train_tracks: list[RecordedTrack],
    val_tracks: list[RecordedTrack],
) -> dict:
    """What the card reports of the trained `model`: physics vs hybrid on the validation and the
    training tracks (`track_eval.summary`), the simulated check (`_sim_check`) and the ship rule."""
    from prediction import track_eval

    print("scoring physics and hybrid on the tracks ...", file=sys.stderr)
    val_summary = track_eval.summary(track_eval.score(val_tracks, model), val_tracks)
    train_summary = track_eval.summary(track_eval.score(train_tracks, model), train_tracks)
    print(f"scoring physics and hybrid on {args.n_val} simulated held-out flights ...", file=sys.stderr)
    return {
        "val_tracks_error_mm": val_summary,
        "val_median_error_mm": _sim_check(args, model),
        "train_tracks_error_mm": train_summary,
        "ship": ship_check(val_summary),
    }


def _command(args: argparse.Namespace, out: Path) -> str:
    """The `ttbot train --tracks` command that reproduces the weights `out` (the card's "command")."""
    command = f"ttbot train --tracks {Path(args.tracks).name} --out {out.name} --prior {args.prior} "
    command += f"--steps {args.steps} --seed {args.seed}"
    if args.init:
        command += f" --init {Path(args.init).name}"
    if args.networks != "both":
        command += f" --networks {args.networks}"
    if _flies_sim(args):
        command += f" --n-train {args.n_train}"
    command += f" --n-val {args.n_val} --distribution {args.distribution}"
    if args.prior == "mixed":
        command += f" --real-share {args.real_share}"
    if args.lr > 0:
        command += f" --lr {args.lr}"
    return command


def _data_card(
    args: argparse.Namespace,
    train_tracks: list[RecordedTrack],
    val_tracks: list[RecordedTrack],
    real: _Real,
    prior: dict,
) -> dict:
    """The card's "data": the tracks file, its split, flights and examples, the prior, the seeds of
    the simulated flights."""
    import hashlib

    from prediction import real_flights

    return {
        "tracks": {
            "file": Path(args.tracks).name,
            "sha256": hashlib.sha256(Path(args.tracks).read_bytes()).hexdigest(),
            "split": "validation where prediction.identify.split(['line N', ...]) holds (sha256 of "
            "'line N' < 0.2: the split `ttbot identify` makes), N the track's line in the file",
            "tracks_train": len(train_tracks),
            "tracks_val": len(val_tracks),
            "val_lines": [t.source_line for t in val_tracks],
            "flights_train_with_mirrored_and_thinned": len(real.f_train),
            "flights_val": len(real.f_val),
            "mirrored": "each training track also mirrored in y = 0 (prediction.real_flights.mirrored)",
            "thinned": "each of those also seen at 1/k of its frame rate, k in "
            f"{list(real_flights.THINNED)} (prediction.real_flights.thinned)",
            "train_examples": len(real.ex),
            "val_examples": len(real.exv),
            "train_bounce_examples": len(real.ex.bounce_idx),
            "val_bounce_examples": len(real.exv.bounce_idx),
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
    }
