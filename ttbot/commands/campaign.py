"""`ttbot campaign FILE`: a grid of trial configurations, N balls each; one table and plots comparing them."""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path
from typing import Any

from ttbot.commands.trials import check_output_folder
from ttbot.errors import InputError

RATES = ("hit_rate", "return_rate")
COLUMNS = (
    "on_target_rate",
    "landing_error_m_median",
    "prediction_error_at_hit_mm_median",
    "plan_ms_p50",
    "plan_ms_p99",
    "obs_to_command_ms_p50",
    "obs_to_command_ms_p99",
    "safety_rejections",
    "beyond_limits_steps",
    "trials_per_s",
)


def register(sub: argparse._SubParsersAction, bench: argparse._SubParsersAction) -> None:
    """Add `ttbot campaign`."""
    p = sub.add_parser(
        "campaign", help="a grid of trial configurations, N balls each: one table and plots comparing them"
    )
    p.add_argument("file", help="campaign file (TOML): n, seed, [base], [grid]; see configs/campaign.toml")
    p.add_argument(
        "--out",
        default="",
        help="write the table (campaign.csv, campaign.json), the plot (campaign.png) and every trial as it "
        "finishes (trials/) to this folder; run again on it, a campaign plays only the missing trials",
    )
    p.add_argument("--executor", choices=("local", "ray"), default="local", help="default local")
    p.add_argument(
        "--workers",
        type=int,
        default=0,
        help="local worker processes, or the CPUs of the in-process Ray instance (default: this machine's)",
    )
    p.add_argument(
        "--address",
        default="",
        help="a Ray cluster (HOST:PORT, or auto on one of its nodes); default: start one in this process",
    )
    p.add_argument(
        "--chunk",
        type=int,
        default=0,
        help="trials per task at most (default 0: ttbot.campaign.MAX_CHUNK, 25); each builds its world once",
    )
    p.add_argument("--zenoh-config", default="", help="Zenoh JSON5 config file (default: loopback only)")
    p.add_argument("--prefix", default="tt", help="key-expression prefix; each chunk keys under its own")
    p.add_argument("--json", action="store_true", help="print the table as one JSON object, last line")
    p.set_defaults(func=_campaign)


def _campaign(args: argparse.Namespace) -> int:
    from ttbot.campaign import MAX_CHUNK, load_campaign, run_campaign

    if args.address and args.executor != "ray":
        raise InputError("--address names a Ray cluster: use it with --executor ray")
    if args.workers < 0 or args.chunk < 0:
        raise InputError("--workers and --chunk must be >= 0 (0: the default)")
    if args.out:
        check_output_folder(args.out, "--out")
    cells = load_campaign(args.file, zenoh_config=args.zenoh_config, prefix=args.prefix)
    out = Path(args.out) if args.out else None
    try:
        result = run_campaign(
            cells,
            out=out,
            executor=args.executor,
            workers=args.workers,
            address=args.address,
            max_chunk=args.chunk or MAX_CHUNK,
        )
    except KeyboardInterrupt:
        if out is not None:
            print(f"interrupted: the finished trials are kept in {out}/trials/; run again to play the rest",
                  file=sys.stderr)  # fmt: skip
        return 130
    summary = result.summary()
    print_table(summary)
    if out is not None:
        write_table(summary, out)
        plot(summary, out / "campaign.png")
        print(f"campaign written to {out}/", file=sys.stderr)
    if args.json:
        print(json.dumps(summary))
    return 0


def _pct(rate: float | None, ci: list[float]) -> str:
    if rate is None:
        return "-"
    return f"{100 * rate:.1f} % ({100 * ci[0]:.1f}-{100 * ci[1]:.1f})"


def _num(v: float | None) -> str:
    return "-" if v is None else f"{v:.3g}"


def print_table(summary: dict[str, Any]) -> None:
    """One line per cell: trials, hit and return rates with their 95 % intervals, latency, trials/s."""
    head = ("cell", "trials", "counted", "hit rate (95 % CI)", "return rate (95 % CI)", "obs->cmd p50/p99 ms")
    rows = [head + ("trials/s",)]
    for c in summary["cells"]:
        rows.append(
            (
                c["label"],
                str(c["n"]),
                str(c["counted"]),
                _pct(c["hit_rate"], c["hit_rate_ci95"]),
                _pct(c["return_rate"], c["return_rate_ci95"]),
                f"{_num(c['obs_to_command_ms_p50'])} / {_num(c['obs_to_command_ms_p99'])}",
                _num(c["trials_per_s"]),
            )
        )
    widths = [max(len(r[i]) for r in rows) for i in range(len(head) + 1)]
    for r in rows:
        print("  ".join(v.ljust(w) for v, w in zip(r, widths, strict=True)).rstrip())
    if not summary["trials_run"]:
        print(f"nothing left to play: all {summary['trials_kept']} trials were kept")
        return
    print(
        f"{summary['trials_run']} trials played ({summary['trials_kept']} kept from before) by "
        f"{summary['workers']} {summary['executor']} workers: {_num(summary['trials_per_s'])} trials/s "
        "(every worker, start-up included; a cell's trials/s is per worker, set-up excluded)"
    )


def write_table(summary: dict[str, Any], folder: Path) -> None:
    """campaign.json (the `--json` object) and campaign.csv (one row per cell) in `folder`."""
    from sim.referee import Outcome

    folder.mkdir(parents=True, exist_ok=True)
    (folder / "campaign.json").write_text(json.dumps(summary, indent=2))
    options = sorted({k for c in summary["cells"] for k in c["config"]})  # columns config.<option>
    with (folder / "campaign.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(
            [
                "cell",
                "label",
                *[f"config.{k}" for k in options],
                "n",
                "counted",
                Outcome.INVALID_INCOMING,
                *[f"{r}{s}" for r in RATES for s in ("", "_ci95_lo", "_ci95_hi")],
                *COLUMNS,
                "messages_lost",
                *Outcome,
            ]
        )
        for c in summary["cells"]:
            w.writerow(
                [
                    c["id"],
                    c["label"],
                    *[_cell_value(c["config"].get(k, "")) for k in options],
                    c["n"],
                    c["counted"],
                    c[Outcome.INVALID_INCOMING],
                    *[v for r in RATES for v in (c[r], *c[f"{r}_ci95"])],
                    *[c[k] for k in COLUMNS],
                    c["messages"]["lost"],
                    *[c["outcomes"][o] for o in Outcome],
                ]
            )


def _cell_value(v: Any) -> str:
    return " ".join(map(str, v)) if isinstance(v, list | tuple) else str(v)


def plot(summary: dict[str, Any], path: Path) -> None:
    """The cells side by side: hit and return rates with their 95 % Wilson intervals, and the share of
    each outcome."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from sim.referee import Outcome
    from ttbot.report import OUTCOME_COLOURS

    cells = summary["cells"]
    labels = [c["label"].replace(" ", "\n") for c in cells]
    y = np.arange(len(cells))[::-1]  # the first cell on top
    height = 1.6 + 0.8 * len(cells)  # [in]
    fig, (rates, shares) = plt.subplots(
        1, 2, figsize=(12, height), sharey=True, gridspec_kw={"width_ratios": [3, 2]}
    )
    for k, (key, colour, name) in enumerate(
        (("hit_rate", "#1f77b4", "hit"), ("return_rate", OUTCOME_COLOURS[Outcome.RETURNED], Outcome.RETURNED))
    ):
        for c, yc in zip(cells, y, strict=True):
            if c[key] is None:
                continue
            lo, hi = c[f"{key}_ci95"]
            rate = 100 * c[key]
            rates.errorbar(
                rate, yc + 0.15 - 0.3 * k, xerr=[[rate - 100 * lo], [100 * hi - rate]], fmt="o", color=colour,
                capsize=4, label=name if c is cells[0] else None,
            )  # fmt: skip
            rates.annotate(f"{rate:.0f}", (rate, yc + 0.15 - 0.3 * k), xytext=(0, 5),
                           textcoords="offset points", ha="center", fontsize=8, color=colour)  # fmt: skip
    rates.set_yticks(y, labels, fontsize=8)
    rates.set_xlabel("rate [%], 95 % Wilson interval")
    lows = [100 * c[f"{key}_ci95"][0] for c in cells for key in RATES if c[key] is not None]
    left = 10 * ((min(lows) - 5) // 10) if lows and min(lows) > 10 else -1  # room for every interval
    rates.set_xlim(left, 101)
    rates.grid(axis="x", alpha=0.3)
    rates.legend(loc="best", fontsize=8)
    rates.set_title("Hit and return rates")
    left = np.zeros(len(cells))
    for outcome, colour in OUTCOME_COLOURS.items():
        share = np.array([c["outcomes"][outcome] / max(c["n"], 1) for c in cells])
        shares.barh(y, 100 * share, left=100 * left, color=colour, label=outcome, height=0.6)
        left += share
    for c, yc in zip(cells, y, strict=True):
        shares.text(101, yc, f"n={c['n']}", va="center", fontsize=8)
    shares.set_xlim(0, 112)
    shares.set_xlabel("share of trials [%]")
    shares.set_title("Outcomes")
    fig.legend(*shares.get_legend_handles_labels(), loc="lower right", ncol=len(Outcome), fontsize=8)
    fig.tight_layout(rect=(0, 0.45 / height, 1, 1))  # room for the outcomes' legend below
    fig.savefig(path, dpi=120)
    plt.close(fig)
