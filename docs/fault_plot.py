"""Draw docs/faults.png: the return rate, with its 95 % Wilson interval, against each fault's level.

Each argument is the `--json` summary of one `ttbot trials --fault NAME=VALUE` run (or of the run
without faults, the level 0 of every fault), e.g.

    ttbot trials --n 100 --camera-mode projected --workers 2 --fault frame_drop=0.1 --json | tail -1 > fd.json
    python docs/fault_plot.py none.json fd.json ... --out docs/faults.png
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
    runs = [json.loads(Path(f).read_text()) for f in args.summaries]
    base = [r for r in runs if "faults" not in r]
    by_fault: dict[str, list[tuple[float, float, float, float]]] = {}
    for r in runs:
        for name, level in (r.get("faults") or {}).items():
            if name != "injected" and isinstance(level, (int, float)) and level:  # restart: a node
                lo, hi = r["return_rate_ci95"]
                by_fault.setdefault(name, []).append((level, r["return_rate"], lo, hi))
    fig, axes = plt.subplots(1, len(by_fault), figsize=(3.2 * len(by_fault), 3.2), sharey=True, squeeze=False)
    for ax, (name, points) in zip(axes[0], sorted(by_fault.items()), strict=True):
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
    axes[0][0].set_ylabel("returned [%] (95 % CI)")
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
