"""The simulated flights the prediction family's commands fly, and their seeds.

Data seeds: training flights use seed 100000 + S and validation flights 200000 + S (`ttbot train
--seed S`), both in randomised worlds; `ttbot eval-prediction --seed S` flies seed 900000 + S, so
held-out flights never share a seed with the training data, in the default world (the one
`ttbot trials` plays in) or, with `--randomised`, in worlds drawn like the training data's.
`datasets` flies (or reads from the cache) the flights of one seed, `sim_data` the training run's
training and validation flights and `sim_card` their entry in a weights card; `check_count` is
the check of a count option (flights, steps).
"""

from __future__ import annotations

import argparse
import sys

TRAIN_SEED_BASE, VAL_SEED_BASE, EVAL_SEED_BASE = 100_000, 200_000, 900_000


def check_count(name: str, n: int, lo: int = 1) -> None:
    """`InputError` unless the option `name`'s count `n` is at least `lo`."""
    from ttbot.errors import InputError

    if n < lo:
        raise InputError(f"{name} must be >= {lo}, got {n}")


def datasets(distribution: str, n: int, seed: int, cache: str = "", randomised: bool = True):  # type: ignore[no-untyped-def]
    """`n` flights of the launcher `distribution` and `seed`, in randomised worlds or the default one
    (`sim.dataset.generate_cached`, cached in the folder `cache`, default the temp dir)."""
    from sim.dataset import DatasetConfig, RandomisationConfig, generate_cached

    rand = RandomisationConfig() if randomised else None
    return generate_cached(
        DatasetConfig(distribution=distribution, n=n, seed=seed, randomise=rand), cache or None
    )


def sim_data(args: argparse.Namespace, rate_hz: float = 0.0, jitter_s: float = 0.0):  # type: ignore[no-untyped-def]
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


def sim_card(
    args: argparse.Namespace, n_ex: int, n_exv: int, rate_hz: float = 0.0, jitter_s: float = 0.0
) -> dict:
    """A weights card's entry for the flights of `sim_data` (same arguments) and the `n_ex` training
    and `n_exv` validation examples made from them."""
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
