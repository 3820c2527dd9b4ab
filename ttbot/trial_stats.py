"""The statistics of a run of trials (`ttbot trials --json`, a campaign's cells): rates and percentiles
(`sim.stats`) of what the simulator measured in each trial (`TrialRecord`), with the message counts, the
cost of real time and the faults injected."""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import asdict
from typing import TYPE_CHECKING, Any

from sim import stats
from sim.referee import Outcome

if TYPE_CHECKING:
    from ttbot.nodes.sim_node import TrialRecord
    from ttbot.trials import TrialsConfig

ON_TARGET_M = 0.2  # a return lands "on target" within this distance of the target [m]
# the incoming ball's bands, lower bound inclusive, upper exclusive: its speed [m/s] and spin rate [rad/s]
# at release (for a ball file, the state after the opponent's racket)
SPEED_BANDS_MPS = ((0.0, 5.0), (5.0, 7.0), (7.0, 10.0), (10.0, math.inf))
SPIN_BANDS_RADPS = ((0.0, 100.0), (100.0, 250.0), (250.0, 400.0), (400.0, math.inf))


def band_label(lo: float, hi: float) -> str:
    """ "5-7", or ">10" for a band without an upper bound."""
    return f">{lo:g}" if math.isinf(hi) else f"{lo:g}-{hi:g}"


BAND_KEYS = ("speed_mps", "spin_radps")  # what `by_band` splits by: the ball's speed, its spin rate


def by_band(records: list[TrialRecord], key: str) -> list[tuple[float, float, list[TrialRecord]]]:
    """The records in each band of `key` (one of `BAND_KEYS`): (low, high, records) per band."""
    edges, value = {
        "speed_mps": (SPEED_BANDS_MPS, lambda r: r.ball.speed),
        "spin_radps": (SPIN_BANDS_RADPS, lambda r: r.ball.spin_rate),
    }[key]
    return [(lo, hi, [r for r in records if lo <= value(r) < hi]) for lo, hi in edges]


def bands(records: list[TrialRecord]) -> dict[str, list[dict[str, Any]]]:
    """The outcomes by the incoming ball's speed band and spin band (`SPEED_BANDS_MPS`,
    `SPIN_BANDS_RADPS`): per band its bounds, `sim.stats.rates` and the count of each outcome."""
    out: dict[str, list[dict[str, Any]]] = {}
    for key in BAND_KEYS:
        out[key] = []
        for lo, hi, members in by_band(records, key):
            outcomes = [r.outcome for r in members]
            counts = Counter(outcomes)
            out[key].append(
                {
                    "band": band_label(lo, hi),
                    "low": lo,
                    "high": None if math.isinf(hi) else hi,
                    **stats.rates(outcomes),
                    "outcomes": {o.value: counts.get(o, 0) for o in Outcome},
                }
            )
    return out


def summarize(
    records: list[TrialRecord], messages: dict[str, Any], play_s: float, config: TrialsConfig
) -> dict[str, Any]:
    """The trials' statistics (the `--json` object). `play_s` [s] is the time spent playing trials (the
    slowest worker's, once its world and nodes are up): `trials_per_s` is the throughput, set-up
    excluded; `wall_s` (added by `run_trials`) includes it."""
    outcomes = Counter(r.outcome for r in records)
    valid = [r for r in records if r.outcome != Outcome.INVALID_INCOMING]
    landing = [r.landing_error_m for r in valid if r.landing_error_m is not None]
    on_target = sum(1 for e in landing if e <= ON_TARGET_M)
    pred_err = [r.prediction_error_at_hit_mm for r in valid if r.prediction_error_at_hit_mm is not None]
    plan_ms = [v for r in records for v in r.plan_ms]
    o2c = [v for r in records for v in r.obs_to_command_ms]
    overall = stats.rates([r.outcome for r in records])
    return {
        **overall,
        "on_target_rate": on_target / len(valid) if valid else None,
        "landing_error_m_median": stats.percentile(landing, 50),
        "outcomes": {o.value: outcomes.get(o, 0) for o in Outcome},
        **{
            kind: stats.rates([r.outcome for r in records if r.serve == (kind == "serves")])
            for kind in ("serves", "rally")
        },
        "bands": bands(records),
        "prediction_error_at_hit_mm_median": stats.percentile(pred_err, 50),
        "plan_ms_p50": stats.percentile(plan_ms, 50),
        "plan_ms_p99": stats.percentile(plan_ms, 99),
        "obs_to_command_ms_p50": stats.percentile(o2c, 50),
        "obs_to_command_ms_p99": stats.percentile(o2c, 99),
        "messages": {"per_key": messages, "lost": sum(v.get("lost", 0) for v in messages.values())},
        "safety_rejections": sum(r.rejected for r in records),
        "beyond_limits_steps": sum(r.beyond_limits_steps for r in records),
        **({"realtime": realtime_summary(records)} if config.realtime else {}),
        **({"faults": faults_summary(records, config)} if config.faults.any else {}),
        "trials_per_s": len(records) / play_s if play_s > 0 else None,
        "seed": config.seed,
        "config": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(config).items()},
    }


def realtime_summary(records: list[TrialRecord]) -> dict[str, Any]:
    """What running at wall-clock pace cost, over the trials (`RealtimeCounts`; times [ms])."""
    rts = [r.realtime for r in records if r.realtime is not None]
    lag = [v for rt in rts for v in rt.world_lag_ms]
    late = [v for rt in rts for v in rt.late_ms]
    frames, steps = sum(r.frames for r in records), sum(rt.steps for rt in rts)
    preds = sum(rt.predictions for rt in rts)
    return {
        "note": "outcomes depend on this machine's timing: not reproducible ball by ball",
        "frames": frames,
        "frames_dropped": sum(rt.frames_dropped for rt in rts),
        "predictions": preds,
        "predictions_superseded": sum(rt.predictions_superseded for rt in rts),
        "commands": sum(r.commands for r in records),
        "late_plans": sum(rt.late_plans for rt in rts),
        "late_ms_p50": stats.percentile(late, 50),
        "world_lag_ms_p50": stats.percentile(lag, 50),
        "world_lag_ms_p99": stats.percentile(lag, 99),
        "world_lag_ms_max": max(lag) if lag else None,
        "steps_behind_share": sum(rt.steps_behind for rt in rts) / steps if steps else None,
        **{
            f"{leg}_ms_{q}": stats.percentile([v for rt in rts for v in getattr(rt, f"{leg}_ms")], p)
            for leg in ("obs_to_prediction", "prediction_to_command", "command_plan")
            for q, p in (("p50", 50), ("p99", 99))
        },
    }


def faults_summary(records: list[TrialRecord], config: TrialsConfig) -> dict[str, Any]:
    """The faults injected (`--fault` names and values) and what they did, summed over the trials."""
    injected: Counter[str] = Counter()
    for r in records:
        injected.update(r.faults)
    return {**config.faults.as_dict(), "injected": dict(injected)}
