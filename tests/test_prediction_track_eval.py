"""Tests of `prediction.track_eval` and `ttbot eval-prediction --tracks`: scoring on recorded tracks."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from prediction import identify
from prediction import track_eval as te
from prediction.physics import rollout
from prediction.predictor import PredictorConfig
from ttbot.cli import main
from ttbot.errors import InputError

RATE_HZ = 150.0
START_POS, START_VEL = [1.2, 0.1, 0.30], [-5.0, -0.3, 0.8]  # bounces near x = -0.3, ends near x = -1.25


def flight(spin: list[float], duration_s: float = 0.6) -> tuple[te.RecordedTrack, float]:
    """A track flown by the predictor's own physics model, sampled at 150 Hz, and its bounce time [s]."""
    phys = replace(PredictorConfig().estimator.physics, dt_s=1.0 / RATE_HZ)
    r = rollout(START_POS, START_VEL, spin, duration_s=duration_s, cfg=phys)
    track = te.RecordedTrack(t=r.times, pos=r.pos[0], spin=np.array(spin, dtype=float), source_line=1)
    return track, float(r.bounce_t[0])


def row(track: te.RecordedTrack, spin: bool = True) -> str:
    obj: dict = {"t": track.t.tolist(), "pos": track.pos.tolist(), "id": 7}
    if spin and track.spin is not None:
        obj["spin"] = track.spin.tolist()
    return json.dumps(obj)


def test_recorded_track_holds_read_only_copies_and_interpolates_linearly():
    """The arrays are read-only copies; positions are linear between samples and held at the ends,
    also across a repeated timestamp."""
    t = np.array([0.0, 0.01, 0.01, 0.03])
    pos = np.array([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0], [4.0, 0, 0]])
    tr = te.RecordedTrack(t=t, pos=pos, spin=None, source_line=3)
    t[0] = 99.0
    assert tr.t[0] == 0.0 and not tr.t.flags.writeable and not tr.pos.flags.writeable
    assert tr.position_at(0.005)[0] == pytest.approx(0.5)
    assert tr.position_at(0.02)[0] == pytest.approx(3.0)
    assert tr.position_at(-1.0)[0] == 0.0 and tr.position_at(1.0)[0] == 4.0


def test_recorded_bounce_is_the_first_low_minimum_of_height():
    """A dip above 6 cm is no bounce; a flat bottom counts once, timed at its middle; no rise, no bounce."""
    z = [0.30, 0.20, 0.25, 0.10, 0.02, 0.02, 0.08, 0.15]
    t = np.arange(len(z)) * 0.01
    tr = te.RecordedTrack(t=t, pos=np.stack([t, 0 * t, z], axis=1), spin=None, source_line=1)
    assert te.recorded_bounce_t(tr) == pytest.approx(0.045)
    down = te.RecordedTrack(t=t, pos=np.stack([t, 0 * t, 0.3 - t], axis=1), spin=None, source_line=1)
    assert math.isnan(te.recorded_bounce_t(down))


def test_physics_mode_scores_its_own_model_with_small_errors():
    """On a spin-free flight of the predictor's own model (150 Hz, with the bounce) physics mode predicts
    every compared position to within 2 mm at 100-300 ms (one sample's travel is 33 mm), before, across
    and after the recorded bounce, which is found within one sample of the model's; the spin estimate
    stays within 5 rad/s of zero."""
    track, bounce_t = flight([0.0, 0.0, 0.0])
    assert abs(te.recorded_bounce_t(track) - bounce_t) <= 1.0 / RATE_HZ
    s = te.score([track], modes=("physics",))
    for lead in te.LEADS_MS:
        e = s.error_mm["physics"][s.lead_ms == lead]
        assert e.size >= 20 and e.max() < 2.0, (lead, e.max())
    assert set(s.phase.tolist()) == {0, 1, 2}
    assert np.median(s.spin_error_radps) < 5.0


def test_physics_mode_learns_the_spin_of_a_spinning_flight():
    """On a topspin flight (-60 rad/s) of its own model, physics mode's median error stays below 5, 15
    and 25 mm at 100, 200 and 300 ms (the longest leads cross the bounce, where the friction's grip
    turns the spin's error into a rebound error) and the spin estimate's median error before the
    bounce below 40 rad/s (the prior is 0 +- 250 rad/s; the saturating lift hides the spin's size)."""
    track, _ = flight([0.0, -60.0, 0.0])
    s = te.score([track], modes=("physics",))
    for lead, limit in zip(te.LEADS_MS, (5.0, 15.0, 25.0), strict=True):
        assert np.median(s.error_mm["physics"][s.lead_ms == lead]) < limit
    assert np.median(s.spin_error_radps) < 40.0


def test_a_spin_along_the_flight_is_invisible_and_said_so():
    """A spin about the flight's own direction makes no lift (w x v = 0): the filter cannot see it and
    its error stays about the spin's size. While the velocity still points the way the spin does (the
    first comparisons; gravity then turns it), that error lies along the velocity, its part across it
    small; the summary's floor (the measured spin's component along the velocity) says so."""
    axis = np.asarray(START_VEL, dtype=float) / np.linalg.norm(START_VEL)
    track, _ = flight((150.0 * axis).tolist())
    s = te.score([track], modes=("physics",))
    out = te.summary(s, [track])
    assert np.median(s.spin_error_radps) > 120.0
    assert np.all(s.spin_error_across_radps[:10] < 0.25 * s.spin_error_radps[:10])
    assert np.all(s.spin_along_radps[:10] > 145.0)
    assert out["measured_spin_along_velocity_rad_s_median"] == pytest.approx(
        float(np.median(s.spin_along_radps)), abs=0.05
    )


def test_jittered_timestamps_still_score_finite_errors():
    """Timestamps jittered by uniform +-3 ms while the positions stay on the even 150 Hz grid (as real
    launcher recordings are) score in both modes without exceptions, every error finite."""
    rng = np.random.default_rng(3)
    even, _ = flight([0.0, -40.0, 10.0])
    jittered = [
        te.RecordedTrack(
            t=even.t + rng.uniform(-0.003, 0.003, even.t.size), pos=even.pos, spin=even.spin, source_line=i
        )
        for i in (1, 2)
    ]
    s = te.score(jittered)
    out = te.summary(s, jittered)
    assert s.lead_ms.size > 0 and np.all(np.isfinite(s.spin_error_radps))
    for mode in te.MODES:
        assert np.all(np.isfinite(s.error_mm[mode]))
        assert all(isinstance(v, float) for v in out[mode].values())


def test_positions_not_seen_are_left_out_and_counted(tmp_path):
    """A null position is a frame where the ball was not seen: the track is scored from the frames
    seen, as the same track without those samples would be, and the summary counts them."""
    track, _ = flight([0.0, -40.0, 0.0])
    lost = set(range(12, track.t.size, 7))
    obj = {"t": track.t.tolist(), "pos": [None if i in lost else p for i, p in enumerate(track.pos.tolist())]}
    f = tmp_path / "gaps.jsonl"
    f.write_text(json.dumps(obj) + "\n")
    (read,) = te.read_tracks(f)
    keep = np.array([i not in lost for i in range(track.t.size)])
    np.testing.assert_array_equal(read.t, track.t[keep])
    np.testing.assert_array_equal(read.pos, track.pos[keep])
    assert read.missing == len(lost)
    thinned = te.RecordedTrack(t=track.t[keep], pos=track.pos[keep], spin=None, source_line=1)
    a, b = te.score([read]), te.score([thinned])
    np.testing.assert_array_equal(a.error_mm["physics"], b.error_mm["physics"])
    assert te.summary(a, [read])["samples_not_seen"] == len(lost)


def test_every_kth_sample_is_observed_and_every_sample_is_the_truth():
    """`every=4`: the predictors see what a rig at a quarter of the rate sees (the same predictions as
    the thinned track's, after the same observations), but each comparison is with the full recording:
    its errors differ from the thinned track's by at most the two truths' difference there."""
    track, _ = flight([0.0, -40.0, 0.0])
    k = 4  # 26.7 ms apart: the targets fall between the thinned samples (at a third, on them)
    thin = te.RecordedTrack(t=track.t[::k], pos=track.pos[::k], spin=track.spin, source_line=1)
    a, b = te.score([track], every=k), te.score([thin])
    assert set(a.t_query) <= set(track.t[::k].tolist()) and a.t_query.min() == thin.t[te.FIRST_QUERY - 1]
    assert a.lead_ms.size >= b.lead_ms.size  # the full recording lasts at least as long
    # the same spin estimates, up to the recorded bounce (found in each recording's own samples)
    n = min(a.spin_error_radps.size, b.spin_error_radps.size)
    assert n > 0
    np.testing.assert_array_equal(a.spin_error_radps[:n], b.spin_error_radps[:n])
    shared = {(t, lead): i for i, (t, lead) in enumerate(zip(a.t_query, a.lead_ms, strict=True))}
    idx = np.array([shared[(t, lead)] for t, lead in zip(b.t_query, b.lead_ms, strict=True)])
    target = b.t_query + b.lead_ms / 1000.0
    gap_mm = 1000.0 * np.array([np.linalg.norm(track.position_at(t) - thin.position_at(t)) for t in target])
    for m in te.MODES:
        diff = np.abs(a.error_mm[m][idx] - b.error_mm[m])
        assert np.all(diff <= gap_mm + 1e-9)
    assert np.any(np.abs(a.error_mm["physics"][idx] - b.error_mm["physics"]) > 1e-6)  # another truth
    with pytest.raises(InputError, match="every"):
        te.score([track], every=0)


def test_held_out_and_every_on_the_command_line(tmp_path, capsys):
    """`--held-out` scores only the tracks the identify split holds out; `--every` is reported with
    the figures; either without --tracks is an error."""
    tracks = [flight([0.0, -20.0 * i, 0.0])[0] for i in range(8)]
    f = tmp_path / "tracks.jsonl"
    f.write_text("".join(row(tr) + "\n" for tr in tracks))
    held = identify.split([f"line {n}" for n in range(1, len(tracks) + 1)])
    assert 0 < held.sum() < len(tracks)
    assert main(["eval-prediction", "--tracks", str(f), "--held-out", "--every", "2", "--json"]) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert res["n"] == held.sum() and res["held_out"] is True and res["every"] == 2
    one = tmp_path / "one.jsonl"
    one.write_text(row(tracks[int(np.flatnonzero(held)[0])]) + "\n")
    assert main(["eval-prediction", "--tracks", str(one), "--every", "2", "--json"]) == 0
    first = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    if held.sum() == 1:
        assert first["physics"] == res["physics"]
    assert main(["eval-prediction", "--every", "2"]) == 2
    assert main(["eval-prediction", "--held-out"]) == 2
    assert main(["eval-prediction", "--tracks", str(f), "--every", "0"]) == 2
    assert "--tracks" in capsys.readouterr().err


GOOD = '{"t": [0.0, 0.01], "pos": [[1, 0, 0.3], [0.95, 0, 0.3]]}'
BAD_LINES = [
    ("not json", "not valid JSON"),
    ("[1, 2]", "expected a JSON object"),
    ('{"pos": [[1, 0, 0.3], [0.9, 0, 0.3]]}', "missing key(s) ['t']"),
    ('{"t": [0, 0.01]}', "missing key(s) ['pos']"),
    ('{"t": 0.1, "pos": [[1, 0, 0.3], [0.9, 0, 0.3]]}', "'t' must be a list"),
    ('{"t": [0, 0.01], "pos": {"x": 1}}', "'pos' must be a list"),
    ('{"t": [0, "a"], "pos": [[1, 0, 0.3], [0.9, 0, 0.3]]}', "'t' sample 1 must be a number"),
    ('{"t": [0, true], "pos": [[1, 0, 0.3], [0.9, 0, 0.3]]}', "'t' sample 1 must be a number"),
    ('{"t": [0, 0.01], "pos": [[1, 0, 0.3], [0.9, 0]]}', "'pos' sample 1 must be a list of 3"),
    ('{"t": [0, 0.01], "pos": [[1, 0, 0.3], 5]}', "'pos' sample 1 must be a list of 3"),
    ('{"t": [0, 0.01, 0.02], "pos": [[1, 0, 0.3], [0.9, 0, 0.3]]}', "'t' has 3 samples but 'pos' has 2"),
    ('{"t": [0, NaN], "pos": [[1, 0, 0.3], [0.9, 0, 0.3]]}', "'t' sample 1 is not finite"),
    ('{"t": [0, 0.01], "pos": [[1, 0, Infinity], [0.9, 0, 0.3]]}', "'pos' sample 0 is not finite"),
    ('{"t": [0, 0.01], "pos": [[1, 0, 1e999], [0.9, 0, 0.3]]}', "'pos' sample 0 is not finite"),
    ('{"t": [0, 0.02, 0.01], "pos": [[1, 0, 0.3], [0.9, 0, 0.3], [0.8, 0, 0.3]]}', "non-decreasing"),
    ('{"t": [0], "pos": [[1, 0, 0.3]]}', "at least 2 samples"),
    ('{"t": [], "pos": []}', "at least 2 samples"),
    ('{"t": [0, 0.01], "pos": [null, [0.9, 0, 0.3]]}', "at least 2 samples with a position"),
    ('{"t": [0, 7, 14], "pos": [[1, 0, 0.3], [0.9, 0, 0.3], [0.8, 0, 0.3]]}', "must be in seconds"),
    ('{"t": [0, 0.01], "pos": [[1, 0, 0.3], [0.9, 0, 0.3]], "spin": [0, 1]}', "'spin' must be a list of 3"),
    ('{"t": [0, 0.01], "pos": [[1, 0, 0.3], [0.9, 0, 0.3]], "spin": 5}', "'spin' must be a list of 3"),
    ('{"t": [0, 0.01], "pos": [[1, 0, 0.3], [0.9, 0, 0.3]], "spin": [0, "x", 0]}', "'spin' must be a number"),
    ('{"t": [0, 0.01], "pos": [[1, 0, 0.3], [0.9, 0, 0.3]], "spin": [0, NaN, 0]}', "'spin' is not finite"),
]


@pytest.mark.parametrize(("bad", "said"), BAD_LINES, ids=[s for _, s in BAD_LINES])
def test_a_bad_line_exits_2_naming_file_and_line(tmp_path, capsys, bad, said):
    """Each kind of bad line (here line 3, after a good line and a comment) exits 2 before anything runs,
    with one line on stderr naming the file and the line, no traceback."""
    f = tmp_path / "tracks.jsonl"
    f.write_text(f"{GOOD}\n# a comment\n{bad}\n{GOOD}\n")
    assert main(["eval-prediction", "--tracks", str(f), "--json"]) == 2
    cap = capsys.readouterr()
    err = cap.err.strip()
    assert err.count("\n") == 0 and f"{f}:line 3: " in err and said in err, err
    assert "Traceback" not in err and cap.out == ""


def test_an_unreadable_or_empty_tracks_file_is_an_error(tmp_path, capsys):
    """A missing file and a file of comments only exit 2 with a one-line message naming the file."""
    for f in (tmp_path / "missing.jsonl", tmp_path / "empty.jsonl"):
        if f.name == "empty.jsonl":
            f.write_text("# nothing\n\n")
        assert main(["eval-prediction", "--tracks", str(f)]) == 2
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and str(f) in err


def test_json_contract(tmp_path, capsys):
    """--json prints, as its last line, n, the medians and p90s per mode and lead, the spin error's median,
    the counts per lead and the medians per phase; a lead nothing reached and a spin never measured
    are null. The text output names the same figures."""
    spinning, _ = flight([0.0, -60.0, 0.0])
    short, _ = flight([0.0, 0.0, 0.0], duration_s=0.25)
    f = tmp_path / "tracks.jsonl"
    f.write_text(row(spinning) + "\n" + row(short, spin=False) + "\n")
    assert main(["eval-prediction", "--tracks", str(f), "--json"]) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    leads = {"100", "200", "300"}
    assert res["n"] == 2 and res["tracks_with_spin"] == 1
    assert res["tracks_with_bounce"] == 1  # the short one ends before its bounce
    for mode in ("physics", "hybrid"):
        for key in (mode, mode + "_p90"):
            assert set(res[key]) == leads and all(isinstance(v, float) for v in res[key].values())
    assert isinstance(res["spin_error_rad_s_median"], float)
    assert set(res["comparisons"]) == leads and all(n > 0 for n in res["comparisons"].values())
    assert set(res["phases"]) == {"before_bounce", "across_bounce", "after_bounce"}
    for ph, per_mode in res["phases"].items():
        assert set(per_mode) == {"physics", "hybrid"} and all(set(v) == leads for v in per_mode.values())
        assert set(res["phase_comparisons"][ph]) == leads
    for lead in leads:
        assert sum(res["phase_comparisons"][ph][lead] for ph in res["phases"]) == res["comparisons"][lead]

    f.write_text(row(short, spin=False) + "\n")
    assert main(["eval-prediction", "--tracks", str(f), "--json"]) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert res["spin_error_rad_s_median"] is None and res["physics"]["300"] is None
    assert res["comparisons"]["300"] == 0 and isinstance(res["physics"]["100"], float)

    assert main(["eval-prediction", "--tracks", str(f)]) == 0
    text = capsys.readouterr().out
    assert "1 recorded track from" in text and "spin error" in text and "after bounce" in text
