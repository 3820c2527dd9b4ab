"""Prediction error at the hit time, at given lead times, for each predictor mode.

For each flight that crosses the hitting plane (true crossing time t_hit, centre p_hit), the
observations are fed in arrival order; at the last one before t_hit - lead each mode predicts,
and the error is |predicted position at t_hit - p_hit| [mm]. The summary is the median per
mode and lead (the seed paper's and Lin et al.'s figure of merit), with the count of flights.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import numpy as np

from prediction.lstm import DualLSTM
from prediction.modes import MODES
from prediction.predictor import Predictor, PredictorConfig
from prediction.train import TrajectoryLike

LEADS_MS = (100, 200, 300)


def errors(
    trajs: Iterable[TrajectoryLike],
    networks: DualLSTM | None,
    config: PredictorConfig | None = None,
    leads_ms: Sequence[int] = LEADS_MS,
    modes: Sequence[str] = MODES,
) -> dict[str, dict[int, list[float]]]:
    """Errors [mm] per mode and lead over the flights (a flight with no track yet at a lead is skipped)."""
    cfg = config or PredictorConfig()
    out: dict[str, dict[int, list[float]]] = {m: {lead: [] for lead in leads_ms} for m in modes}
    for tr in trajs:
        if math.isnan(tr.hit_t):
            continue
        pred = Predictor(cfg, networks=networks) if networks is not None else Predictor(
            PredictorConfig(mode="physics", hit_plane_x_m=cfg.hit_plane_x_m, estimator=cfg.estimator)
        )  # fmt: skip
        queries = sorted(leads_ms, reverse=True)
        qi = 0
        for t, z in zip(tr.obs_t, tr.obs_xyz, strict=True):
            while qi < len(queries) and t > tr.hit_t - queries[qi] / 1000.0:
                _score(pred, tr, queries[qi], modes, out)
                qi += 1
            if qi == len(queries):
                break
            pred.observe(float(t), z)
    return out


def _score(pred: Predictor, tr: TrajectoryLike, lead: int, modes: Sequence[str], out: dict) -> None:
    for m in modes:
        track = pred.track(m)
        if track is None:
            continue
        err = float(np.linalg.norm(track.at(tr.hit_t) - tr.true_pos(tr.hit_t)))
        out[m][lead].append(1000.0 * err)


def summary(errs: dict[str, dict[int, list[float]]]) -> dict[str, dict[str, float]]:
    """Median errors [mm], rounded to 0.1 mm; NaN where no flight was scored."""
    return {
        m: {str(lead): round(float(np.median(v)), 1) if v else float("nan") for lead, v in per.items()}
        for m, per in errs.items()
    }
