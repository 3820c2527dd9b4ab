"""Trial reports: the outcome table on stdout, and `--report DIR` (JSON, per-trial CSV, PNG plots)."""

from __future__ import annotations

import csv
import json
import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from prediction.table import HALF_LENGTH_M, HALF_WIDTH_M
from sim.faults import Faults
from sim.referee import EventKind, Outcome
from ttbot.nodes.sim_node import TrialRecord
from ttbot.trial_stats import ON_TARGET_M, band_label, by_band
from ttbot.trials import TrialsResult

OUTCOME_COLOURS = {  # each outcome's colour in every plot (these reports, `ttbot campaign`'s)
    Outcome.RETURNED: "#2ca02c",
    Outcome.HIT_NET: "#ff7f0e",
    Outcome.HIT_OUT: "#d62728",
    Outcome.MISSED: "#7f7f7f",
    Outcome.INVALID_INCOMING: "#c7c7c7",
}


def _fmt(v: Any, pct: bool = False) -> str:
    if v is None:
        return "-"
    return f"{100 * v:.1f} %" if pct else f"{v:.3g}"


def _rate(s: dict[str, Any], key: str, what: str = "") -> str:
    """A rate of `sim.stats.rates` with its interval: "96.0 %<what>  (95 % CI 90.2-98.4 %)"."""
    lo, hi = s[key + "_ci95"]
    return f"{_fmt(s[key], True)}{what}  (95 % CI {100 * lo:.1f}-{100 * hi:.1f} %)"


def _of(band: dict[str, Any]) -> str:
    """A band's "returned/counted" ("-" when none counted)."""
    n = band["counted"]
    return f"{band['outcomes'][Outcome.RETURNED.value]}/{n}" if n else "-"


def print_table(s: dict[str, Any]) -> None:
    """The outcome rates as a plain-text table."""
    rows = [
        ("trials", f"{s['n']} ({s['counted']} counted, {s[Outcome.INVALID_INCOMING]} invalid incoming)"),
        *(
            [("INCOMPLETE", f"{s['n']} of {s['n_planned']} played: {s['incomplete_reason']}")]
            if s.get("incomplete")
            else []
        ),
        ("hit rate", _rate(s, "hit_rate")),
        ("return rate", _rate(s, "return_rate")),
        (f"on target (< {ON_TARGET_M:g} m)", _fmt(s["on_target_rate"], True)),
        ("landing error median", f"{_fmt(s['landing_error_m_median'])} m"),
        ("prediction error at hit", f"{_fmt(s['prediction_error_at_hit_mm_median'])} mm (median)"),
        ("plan time p50 / p99", f"{_fmt(s['plan_ms_p50'])} / {_fmt(s['plan_ms_p99'])} ms"),
        (
            "obs -> command p50 / p99",
            f"{_fmt(s['obs_to_command_ms_p50'])} / {_fmt(s['obs_to_command_ms_p99'])} ms",
        ),
        *[
            (label, f"{k['counted']} counted of {k['n']}, {_rate(k, 'return_rate', ' returned')}")
            for kind, label in (("serves", "serves"), ("rally", "rally balls"))
            if (k := s.get(kind)) and k["n"]
        ],
        *[
            (f"returned by {what}", "  ".join(f"{b['band']}: {_of(b)}" for b in s["bands"][key]))
            for key, what in (("speed_mps", "speed [m/s]"), ("spin_radps", "spin [rad/s]"))
            if "bands" in s
        ],
        ("messages lost", str(s["messages"]["lost"])),
        ("trials per second", _fmt(s["trials_per_s"])),
    ]
    if f := s.get("faults"):
        set_ = ", ".join(Faults.parse([f"{k}={v}" for k, v in f.items() if k != "injected" and v]).items())
        did = ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in f["injected"].items() if v)
        rows.append(("faults", f"{set_}: {did or 'nothing injected'}"))
    if rt := s.get("realtime"):
        rows += [
            ("real time", rt["note"]),
            ("  frames dropped", f"{rt['frames_dropped']} of {rt['frames']} (perception busy)"),
            ("  predictions superseded", f"{rt['predictions_superseded']} of {rt['predictions']}"),
            (
                "  plans too late",
                f"{rt['late_plans']} of {rt['commands']} (median {_fmt(rt['late_ms_p50'])} ms)",
            ),
            (
                "  obs -> prediction p50 / p99",
                f"{_fmt(rt['obs_to_prediction_ms_p50'])} / {_fmt(rt['obs_to_prediction_ms_p99'])} ms",
            ),
            (
                "  prediction -> command",
                f"{_fmt(rt['prediction_to_command_ms_p50'])} / {_fmt(rt['prediction_to_command_ms_p99'])} ms "
                f"(its plan {_fmt(rt['command_plan_ms_p50'])} / {_fmt(rt['command_plan_ms_p99'])} ms)",
            ),
            (
                "  world lag p50 / p99 / max",
                f"{_fmt(rt['world_lag_ms_p50'])} / {_fmt(rt['world_lag_ms_p99'])} / "
                f"{_fmt(rt['world_lag_ms_max'])} ms ({_fmt(rt['steps_behind_share'], True)} of steps behind)",
            ),
        ]
    rows += [(f"  {k}", str(v)) for k, v in s["outcomes"].items()]
    width = max(len(r[0]) for r in rows)
    print("\n".join(f"{k:<{width}}  {v}" for k, v in rows))


def write_report(result: TrialsResult, folder: str | Path) -> None:
    """Write summary.json, trials.csv and the plots into `folder`, all or nothing.

    The files are made in a temporary folder beside `folder` (same file system), then moved in: the whole
    folder in one rename when `folder` is new; else file by file (`os.replace`, atomic each), summary.json
    last, so that the files of another run's report, or other files of the user's, are left alone. A write
    that fails or is interrupted therefore leaves the last report as it was, and a summary.json is never
    newer than the plots beside it."""
    out = Path(folder).resolve()
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.partial-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    try:
        _write_files(result, tmp)
        if not out.exists():
            tmp.rename(out)
            return
        for f in sorted(tmp.iterdir(), key=lambda f: f.name == "summary.json"):
            os.replace(f, out / f.name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _write_files(result: TrialsResult, out: Path) -> None:
    (out / "summary.json").write_text(json.dumps(result.summary, indent=2))
    with (out / "trials.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(
            [
                "trial",
                "outcome",
                "serve",
                "spin_type",
                "speed_mps",
                "spin_radps",
                "pos",
                "vel",
                "spin",
                "target",
                "events",
                "hit_time_s",
                "planned_hit",
                "plan_status",
                "commands",
                "landing",
                "landing_error_m",
                "prediction_error_at_hit_mm",
            ]
        )
        for r in result.records:
            b = r.ball
            w.writerow(
                [
                    r.index,
                    r.outcome,
                    int(r.serve),
                    b.spin_type,
                    f"{b.speed:.3f}",
                    f"{b.spin_rate:.1f}",
                    _vec(b.pos),
                    _vec(b.vel),
                    _vec(b.spin),
                    _vec(r.target),
                    " ".join(f"{t:.3f}:{k}" for t, k, _ in r.events),
                    "" if r.hit_time is None else f"{r.hit_time:.4f}",
                    "" if r.planned_hit is None else _vec(r.planned_hit),
                    r.plan_status,
                    r.commands,
                    "" if r.landing is None else _vec(r.landing),
                    "" if r.landing_error_m is None else f"{r.landing_error_m:.3f}",
                    "" if r.prediction_error_at_hit_mm is None else f"{r.prediction_error_at_hit_mm:.1f}",
                ]
            )
    _plots(result, out)


def _vec(v: Any) -> str:
    return " ".join(f"{float(x):.4f}" for x in v)


def _plots(result: TrialsResult, out: Path) -> None:
    """The report's PNG plots: where the balls landed, the outcomes by kind of ball, the prediction error."""
    import matplotlib

    matplotlib.use("Agg")
    _landing_plot(result.records, out / "landing.png")
    _outcomes_plot(result.records, out / "outcomes.png")
    predictor = result.summary["config"]["predictor"]
    _prediction_error_plot(result.records, predictor, out / "prediction_error.png")


def _landing_plot(recs: list[TrialRecord], path: Path) -> None:
    """The first bounce after the racket of each return, net and out ball, on a drawn table, with the
    targets and their circles of `ON_TARGET_M`."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.8))
    ax.add_patch(
        plt.Rectangle(
            (-HALF_LENGTH_M, -HALF_WIDTH_M), 2 * HALF_LENGTH_M, 2 * HALF_WIDTH_M, color="#1b3d8f", zorder=0
        )
    )
    ax.plot([0, 0], [-0.915, 0.915], color="k", lw=3, label="net")
    ax.plot([-HALF_LENGTH_M, HALF_LENGTH_M], [0, 0], color="w", lw=0.8)
    for outcome in (Outcome.RETURNED, Outcome.HIT_OUT, Outcome.HIT_NET):
        colour = OUTCOME_COLOURS[outcome]
        firsts = []
        for r in recs:
            if r.outcome != outcome or r.hit_time is None:
                continue
            after = [
                e
                for e in r.events
                if e[0] > r.hit_time
                and e[1] in (EventKind.BOUNCE_OPPONENT, EventKind.BOUNCE_ROBOT, EventKind.FLOOR)
            ]
            if after:
                firsts.append(after[0][2])
        if firsts:
            a = np.array(firsts)
            ax.scatter(a[:, 0], a[:, 1], s=14, color=colour, label=f"{outcome} ({len(firsts)})", zorder=3)
    targets = np.array([r.target for r in recs]).reshape(-1, 2)  # none where a node died in the first trial
    ax.scatter(targets[:, 0], targets[:, 1], marker="+", s=60, color="yellow", label="target", zorder=2)
    for t in {tuple(x) for x in targets.tolist()}:
        ax.add_patch(plt.Circle(t, ON_TARGET_M, fill=False, color="yellow", ls="--", zorder=2))
    ax.set_xlim(-2.2, 2.2)
    ax.set_ylim(-1.3, 1.3)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m] (robot at left)")
    ax.set_ylabel("y [m]")
    ax.set_title("First bounce after the racket")
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _outcomes_plot(recs: list[TrialRecord], path: Path) -> None:
    """The share of each outcome by spin type (unless every ball came from a file), by speed band and by
    spin band (`ttbot.trial_stats`)."""
    import matplotlib.pyplot as plt

    groups = {
        "spin type": [
            (k, [r for r in recs if r.ball.spin_type == k])
            for k in ("topspin", "backspin", "sidespin", "none", "file")
        ],
        **{
            title: [(band_label(lo, hi), members) for lo, hi, members in by_band(recs, key)]
            for key, title in (("speed_mps", "speed band [m/s]"), ("spin_radps", "spin band [rad/s]"))
        },
    }
    if all(r.ball.spin_type == "file" for r in recs):  # balls from a file have no spin type
        del groups["spin type"]
    fig, axes = plt.subplots(1, len(groups), figsize=(5 * len(groups), 4), squeeze=False)
    axes = axes[0]
    for ax, (title, rows) in zip(axes, groups.items(), strict=True):
        rows = [(k, rs) for k, rs in rows if rs]
        bottom = np.zeros(len(rows))
        for outcome, colour in OUTCOME_COLOURS.items():
            share = np.array([sum(r.outcome == outcome for r in rs) / len(rs) for _, rs in rows])
            ax.bar([k for k, _ in rows], share, bottom=bottom, color=colour, label=outcome)
            bottom += share
        for i, (_, rs) in enumerate(rows):
            ax.text(i, 1.01, f"n={len(rs)}", ha="center", fontsize=8)
        ax.set_ylim(0, 1.1)
        ax.set_title(f"Outcome by {title}")
        ax.set_ylabel("share of trials")
    axes[-1].legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _prediction_error_plot(recs: list[TrialRecord], predictor: str, path: Path) -> None:
    """Each prediction's error at the racket's contact against how long before it the prediction came,
    with the median in 25 ms bins."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    pts = (
        np.array([p for r in recs for p in r.prediction_errors])
        if any(r.prediction_errors for r in recs)
        else None
    )
    if pts is not None:
        ax.scatter(1000 * pts[:, 0], pts[:, 1], s=3, alpha=0.3, color="#1f77b4")
        edges = np.arange(0, 1000 * pts[:, 0].max() + 25, 25)
        mids, meds = [], []
        for lo, hi in zip(edges[:-1], edges[1:], strict=True):
            sel = (1000 * pts[:, 0] >= lo) & (1000 * pts[:, 0] < hi)
            if sel.sum() >= 3:
                mids.append((lo + hi) / 2)
                meds.append(float(np.median(pts[sel, 1])))
        ax.plot(mids, meds, color="k", lw=2, label="median")
        ax.set_yscale("log")
        ax.legend()
    ax.set_xlabel("time to racket contact [ms]")
    ax.set_ylabel("predicted position error at contact [mm]")
    ax.set_title(f"Prediction error ({predictor})")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
