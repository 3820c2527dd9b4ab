"""Draw docs/faults.png: the return rate, with its 95 % Wilson interval, against each fault's level.

Each argument is a fault campaign's table (`campaign.json`: each cell one fault level, the cell without
faults the level 0 of every fault) or the `--json` summary of one `ttbot trials --fault NAME=VALUE` run:

    ttbot campaign configs/faults.toml --out reports/faults
    python docs/fault_plot.py reports/faults/campaign.json --out docs/faults.png

A `restart=NODE` cell has a node, not a level: it is not drawn (the README's table gives it).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("summaries", nargs="+", help="trials --json summaries")
    p.add_argument("--out", default="docs/faults.png")
    args = p.parse_args()
    runs = []
    for f in args.summaries:
        data = json.loads(Path(f).read_text())
        runs += data["cells"] if "cells" in data else [data]
    base = [r for r in runs if "faults" not in r]
    by_fault: dict[str, list[tuple[float, float, float, float]]] = {}
    for r in runs:
        for name, level in (r.get("faults") or {}).items():
            if name != "injected" and isinstance(level, (int, float)) and level:  # restart: a node
                lo, hi = r["return_rate_ci95"]
                by_fault.setdefault(name, []).append((level, r["return_rate"], lo, hi))
    cols = min(4, len(by_fault))
    rows = -(-len(by_fault) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 3.0 * rows), sharey=True, squeeze=False)
    for ax in axes.flat[len(by_fault) :]:
        ax.set_visible(False)
    for ax, (name, points) in zip(axes.flat, sorted(by_fault.items()), strict=False):
        if base:
            lo, hi = base[0]["return_rate_ci95"]
            points = [(0.0, base[0]["return_rate"], lo, hi), *points]
        points.sort()
        x = [p[0] for p in points]
        y = [100 * p[1] for p in points]
        err = [[100 * (p[1] - p[2]) for p in points], [100 * (p[3] - p[1]) for p in points]]
        ax.errorbar(x, y, yerr=err, marker="o", capsize=3)
        ax.set_title(name)
        units = {
            "blind": "seconds blind",
            "delay": "largest extra latency [ms]",
            "torque_noise": "std / limit",
        }
        ax.set_xlabel(units.get(name, "probability"))
        ax.grid(alpha=0.3)
    for row in axes:
        row[0].set_ylabel("returned [%] (95 % CI)")
    axes[0][0].set_ylim(0, 102)
    n = runs[0]["n"]
    fig.suptitle(
        f"return rate against each fault's level ({n} amateur balls per point, projected cameras)",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
