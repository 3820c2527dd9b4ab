"""The predictor scored on recorded ball tracks (`ttbot eval-prediction --tracks FILE`).

A tracks file is JSON Lines, one recorded flight a line, world frame, SI:
`{"t": [s, ...], "pos": [[x, y, z], ...]}` with an optional `"spin": [wx, wy, wz]` [rad/s] (the
measured spin, one vector per track; null: not measured); other keys are ignored. A position may be
null: the ball was not seen in that frame (the sample is left out and counted, `samples_not_seen`).
Times are seconds: a track whose median step exceeds `MAX_MEDIAN_STEP_S` is refused (milliseconds,
most likely). Blank lines and lines starting with `#` are skipped. Every line is validated before
anything runs: a bad line raises `InputError` naming the file and the line.

Scoring: each track's positions are fed in order, without noise, to a fresh `Predictor` per mode
(no covariance: the filter's default observation noise). After each observation from the
`FIRST_QUERY`-th on, every mode predicts; for each lead whose target time t_now + lead the recording
still covers, the error is the distance [mm] from the predicted position at that time to the
recorded one, linearly interpolated between the samples. A comparison is kept only where every mode
predicted, so the modes are scored on the same comparisons. Each is labelled by the track's recorded
first bounce (`recorded_bounce_t`): "before" (query and target before it), "across" (query before,
target at or after it) or "after" (both at or after it). The filter's spin estimate is compared with
the measured spin after each of those observations before the recorded bounce (the bounce changes the
spin; a launcher rig measures it before).

`every` K > 1 scores the tracks as a rig at 1/K of their rate would see them: every K-th sample is
an observation, the first of each track among them, while the truth (the recorded positions the
predictions are compared with, and the recorded bounce) still comes from every sample.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from prediction.lstm import DualLSTM
from prediction.predictor import Predictor, PredictorConfig, load_networks
from prediction.recorded import first_bounce_bottom, json_lines
from ttbot.arrays import frozen_array
from ttbot.errors import InputError

FloatArray = NDArray[np.float64]
LEADS_MS = (100, 200, 300)
MODES = ("physics", "hybrid")
PHASES = ("before_bounce", "across_bounce", "after_bounce")
FIRST_QUERY = 8  # the first observation (1-based) after which the modes predict
BOUNCE_MAX_Z_M = 0.06  # a recorded bounce is a local minimum of z below this height [m]
MAX_MEDIAN_STEP_S = 0.1  # a ball track's samples are closer in time than this [s] (10 Hz)


@dataclass(frozen=True)
class RecordedTrack:
    """One recorded flight; the arrays are read-only copies.

    Attributes:
        t: sample times [s] (N,), non-decreasing, N >= 2.
        pos: ball centres [m] (N, 3).
        spin: the measured spin [rad/s] (3,), or None where not measured.
        source_line: the line of the tracks file it was read from (1-based) [-].
        missing: samples of the line whose position was null (the ball not seen), left out of `t`
            and `pos` [-].
    """

    t: FloatArray
    pos: FloatArray
    spin: FloatArray | None
    source_line: int
    missing: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "t", frozen_array(self.t, (-1,)))
        object.__setattr__(self, "pos", frozen_array(self.pos, (-1, 3)))
        if self.spin is not None:
            object.__setattr__(self, "spin", frozen_array(self.spin, (3,)))

    def position_at(self, t: float) -> FloatArray:
        """The recorded centre at time `t` [s] [m] (3,), linear between samples, held at the ends."""
        ts = self.t
        if t <= ts[0]:
            return np.array(self.pos[0])
        if t >= ts[-1]:
            return np.array(self.pos[-1])
        j = int(np.searchsorted(ts, t, side="right")) - 1  # ts[j] <= t < ts[j + 1]
        u = (t - ts[j]) / (ts[j + 1] - ts[j])
        return np.asarray((1.0 - u) * self.pos[j] + u * self.pos[j + 1], dtype=np.float64)


def _number(where: str, what: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise InputError(f"{where}: {what} must be a number, got {v!r:.60}")
    try:
        f = float(v)
    except OverflowError:
        f = math.inf
    if not math.isfinite(f):
        raise InputError(f"{where}: {what} is not finite ({v!r:.60})")
    return f


def parse_track(obj: dict[str, Any], where: str, line: int) -> RecordedTrack:
    """One track from one JSON object; `where` ("file:line N") prefixes every error, `line` is N."""
    missing = [k for k in ("t", "pos") if k not in obj]
    if missing:
        raise InputError(f"{where}: missing key(s) {missing}")
    t_raw, pos_raw = obj["t"], obj["pos"]
    if not isinstance(t_raw, list):
        raise InputError(f"{where}: 't' must be a list of times [s], got {type(t_raw).__name__}")
    if not isinstance(pos_raw, list):
        raise InputError(f"{where}: 'pos' must be a list of [x, y, z] [m], got {type(pos_raw).__name__}")
    t = [_number(where, f"'t' sample {i}", v) for i, v in enumerate(t_raw)]
    if len(t) != len(pos_raw):
        raise InputError(f"{where}: 't' has {len(t)} samples but 'pos' has {len(pos_raw)}")
    back = next((i for i in range(1, len(t)) if t[i] < t[i - 1]), None)
    if back is not None:
        raise InputError(
            f"{where}: times must be non-decreasing: 't' sample {back} ({t[back]} s) "
            f"is before sample {back - 1} ({t[back - 1]} s)"
        )
    step = float(np.median(np.diff(t))) if len(t) > 2 else 0.0
    if step > MAX_MEDIAN_STEP_S:
        raise InputError(
            f"{where}: 't' must be in seconds: its median step between samples is {step:.6g}, "
            f"more than a ball track's {MAX_MEDIAN_STEP_S} s (milliseconds?)"
        )
    pos, seen = [], []
    for i, p in enumerate(pos_raw):
        if p is None:  # the ball not seen in that frame
            continue
        if not isinstance(p, list) or len(p) != 3:
            raise InputError(
                f"{where}: 'pos' sample {i} must be a list of 3 numbers (or null: not seen), got {p!r:.60}"
            )
        pos.append([_number(where, f"'pos' sample {i}", v) for v in p])
        seen.append(t[i])
    if len(seen) < 2:
        raise InputError(
            f"{where}: a track needs at least 2 samples with a position (not null), got {len(seen)}"
        )
    spin_raw = obj.get("spin")
    spin = None
    if spin_raw is not None:
        if not isinstance(spin_raw, list) or len(spin_raw) != 3:
            raise InputError(f"{where}: 'spin' must be a list of 3 numbers [rad/s], got {spin_raw!r:.60}")
        spin = np.array([_number(where, "'spin'", v) for v in spin_raw])
    return RecordedTrack(
        t=np.array(seen), pos=np.array(pos), spin=spin, source_line=line, missing=len(t) - len(seen)
    )


def read_tracks(path: str | Path) -> list[RecordedTrack]:
    """All tracks of a tracks file, in order; raises `InputError` (file:line N) on the first bad line."""
    return [parse_track(obj, where, i) for i, where, obj in json_lines(path, "tracks", "tracks")]


def recorded_bounce_t(track: RecordedTrack, max_z_m: float = BOUNCE_MAX_Z_M) -> float:
    """The recorded first bounce [s]: the first local minimum of z below `max_z_m` [m] where z stops
    falling and starts rising (a run of equal heights at the bottom counts as one minimum, timed at
    its middle); NaN if the track has none."""
    bottom = first_bounce_bottom(track.pos[:, 2], max_z_m)
    return math.nan if bottom is None else float(0.5 * (track.t[bottom[0]] + track.t[bottom[1]]))


class Scores(NamedTuple):
    """Per-comparison results of `score` (K position comparisons, M spin comparisons).

    Attributes:
        track: index of the track in the list scored (K,).
        t_query: time of the observation after which the modes predicted [s] (K,).
        lead_ms: lead of the target time after the query [ms] (K,).
        phase: index into `PHASES` (K,).
        error_mm: mode -> distance of the predicted from the recorded position [mm] (K,).
        spin_error_radps: |estimated - measured spin| [rad/s] (M,).
        spin_error_across_radps: the part of that error across the estimated velocity [rad/s] (M,): the
            spin the flight's curve reveals (the lift is w x v).
        spin_along_radps: |measured spin . v / |v||, the measured spin's component along the estimated
            velocity [rad/s] (M,): no flight curve reveals it, a floor under `spin_error_radps`.
    """

    track: NDArray[np.int64]
    t_query: FloatArray
    lead_ms: NDArray[np.int64]
    phase: NDArray[np.int64]
    error_mm: dict[str, FloatArray]
    spin_error_radps: FloatArray
    spin_error_across_radps: FloatArray
    spin_along_radps: FloatArray


def _phase(t_query: float, t_target: float, t_bounce: float) -> int:
    """Index into `PHASES` of a comparison from `t_query` to `t_target` [s] (`t_bounce` NaN: no bounce)."""
    if math.isnan(t_bounce) or t_target < t_bounce:
        return 0
    return 1 if t_query < t_bounce else 2


def score(
    tracks: Sequence[RecordedTrack],
    networks: DualLSTM | None = None,
    config: PredictorConfig | None = None,
    modes: Sequence[str] = MODES,
    leads_ms: Sequence[int] = LEADS_MS,
    every: int = 1,
) -> Scores:
    """Score each mode on each track (module docstring).

    Args:
        tracks: the recorded flights.
        networks: the dual LSTM for the modes other than "physics" (None: load `config.weights`,
            or the shipped ones, once).
        config: the predictors' settings; `mode` is replaced by each mode scored.
        modes: the modes compared.
        leads_ms: the leads [ms].
        every: observe every `every`-th sample, a rig at 1/every of the tracks' rate (the truth
            from every sample).
    """
    if not (isinstance(every, int) and every >= 1):
        raise InputError(f"every: a whole number of samples >= 1, got {every!r}")
    base = config or PredictorConfig()
    if networks is None and any(m != "physics" for m in modes):
        networks, _ = load_networks(base.weights, base.lstm)
    rows: dict[str, list] = {"track": [], "t_query": [], "lead_ms": [], "phase": []}
    errs: dict[str, list[float]] = {m: [] for m in modes}
    spin_errs: list[tuple[float, float, float]] = []
    for k, tr in enumerate(tracks):
        preds = {
            m: Predictor(replace(base, mode=m), networks=None if m == "physics" else networks) for m in modes
        }
        _score_track(k, tr, preds, leads_ms, rows, errs, spin_errs, every)
    spin = np.array(spin_errs, dtype=np.float64).reshape(-1, 3)
    return Scores(
        track=np.array(rows["track"], dtype=np.int64),
        t_query=np.array(rows["t_query"], dtype=np.float64),
        lead_ms=np.array(rows["lead_ms"], dtype=np.int64),
        phase=np.array(rows["phase"], dtype=np.int64),
        error_mm={m: np.array(v, dtype=np.float64) for m, v in errs.items()},
        spin_error_radps=spin[:, 0],
        spin_error_across_radps=spin[:, 1],
        spin_along_radps=spin[:, 2],
    )


def _score_track(
    k: int,
    tr: RecordedTrack,
    preds: dict[str, Predictor],
    leads_ms: Sequence[int],
    rows: dict[str, list],
    errs: dict[str, list[float]],
    spin_errs: list[tuple[float, float, float]],
    every: int = 1,
) -> None:
    """Feed track number `k` (every `every`-th sample of it) to the fresh predictors `preds` (mode ->
    predictor) and append its comparisons (module docstring) to `score`'s columns: `rows` (track,
    query time [s], lead [ms], phase), `errs` (mode -> error [mm]) and `spin_errs` (`_spin_errors`
    [rad/s])."""
    spin_from = preds.get("physics", next(iter(preds.values())))  # every mode runs the same filter
    t_bounce, t_end = recorded_bounce_t(tr), float(tr.t[-1])
    for n, i in enumerate(range(0, len(tr.t), every)):
        t_now = float(tr.t[i])
        for pred in preds.values():
            pred.observe(t_now, tr.pos[i])
        if n < FIRST_QUERY - 1:
            continue
        est = spin_from.estimator.estimate()
        if tr.spin is not None and est is not None and not t_now >= t_bounce:  # measured before it
            spin_errs.append(_spin_errors(est.spin, est.vel, tr.spin))
        leads = [lead for lead in leads_ms if t_now + lead / 1000.0 <= t_end]
        if not leads:
            continue
        predicted = {m: pred.track(m) for m, pred in preds.items()}
        if any(p is None for p in predicted.values()):
            continue
        for lead in leads:
            target = t_now + lead / 1000.0
            truth = tr.position_at(target)
            for key, v in zip(rows, (k, t_now, lead, _phase(t_now, target, t_bounce)), strict=True):
                rows[key].append(v)
            for m, p in predicted.items():
                assert p is not None
                errs[m].append(1000.0 * float(np.linalg.norm(p.at(target) - truth)))


def _spin_errors(est: FloatArray, vel: FloatArray, measured: FloatArray) -> tuple[float, float, float]:
    """|est - measured|, its part across the velocity `vel` and |measured . v / |v|| [rad/s]."""
    d = est - measured
    u = vel / max(float(np.linalg.norm(vel)), 1e-9)
    return float(np.linalg.norm(d)), float(np.linalg.norm(d - (d @ u) * u)), abs(float(measured @ u))


def _stat(v: FloatArray, q: float) -> float | None:
    return round(float(np.percentile(v, q)), 1) if v.size else None


def summary(
    scores: Scores, tracks: Sequence[RecordedTrack], leads_ms: Sequence[int] = LEADS_MS
) -> dict[str, Any]:
    """The figures of `ttbot eval-prediction --tracks --json` for `scores` of `tracks`.

    Medians and 90th percentiles [mm] per mode and lead (keys "100"...), the same medians per phase,
    the counts, and the spin error's median and 90th percentile [rad/s] with the median of its part
    across the velocity and of the measured spin's component along it (which no flight curve reveals);
    None (JSON null) where nothing was compared. Rounded to 0.1.
    """
    out: dict[str, Any] = {
        "n": len(tracks),
        "tracks_with_spin": sum(tr.spin is not None for tr in tracks),
        "samples_not_seen": sum(tr.missing for tr in tracks),
        "tracks_with_bounce": sum(not math.isnan(recorded_bounce_t(tr)) for tr in tracks),
    }
    for q, suffix in ((50, ""), (90, "_p90")):
        for m, e in scores.error_mm.items():
            out[m + suffix] = {str(lead): _stat(e[scores.lead_ms == lead], q) for lead in leads_ms}
    out["spin_error_rad_s_median"] = _stat(scores.spin_error_radps, 50)
    out["spin_error_rad_s_p90"] = _stat(scores.spin_error_radps, 90)
    out["spin_error_across_velocity_rad_s_median"] = _stat(scores.spin_error_across_radps, 50)
    out["measured_spin_along_velocity_rad_s_median"] = _stat(scores.spin_along_radps, 50)
    out["comparisons"] = {str(lead): int(np.sum(scores.lead_ms == lead)) for lead in leads_ms}
    out["spin_comparisons"] = int(scores.spin_error_radps.size)
    out["phases"] = {
        ph: {
            m: {str(lead): _stat(e[(scores.phase == i) & (scores.lead_ms == lead)], 50) for lead in leads_ms}
            for m, e in scores.error_mm.items()
        }
        for i, ph in enumerate(PHASES)
    }
    out["phase_comparisons"] = {
        ph: {str(lead): int(np.sum((scores.phase == i) & (scores.lead_ms == lead))) for lead in leads_ms}
        for i, ph in enumerate(PHASES)
    }
    return out


def track_metric(
    tracks: Sequence[RecordedTrack], config: PredictorConfig | None = None
) -> Callable[[DualLSTM], float]:
    """Early stopping's `val_metric` on recorded tracks (`prediction.train_loop.fit`): the hybrid's
    median error over the physics model's (`score`), averaged over the leads 100, 200, 300 ms; below
    1 where the networks help."""
    phys = score(tracks, config=config, modes=("physics",))
    leads = LEADS_MS
    ref = [float(np.median(phys.error_mm["physics"][phys.lead_ms == lead])) for lead in leads]

    def metric(model: DualLSTM) -> float:
        s = score(tracks, model, config, modes=("hybrid",))
        e = s.error_mm["hybrid"]
        return float(
            np.mean([np.median(e[s.lead_ms == lead]) / r for lead, r in zip(leads, ref, strict=True)])
        )

    return metric
