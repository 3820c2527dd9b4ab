"""Tests of prediction.real_flights: recorded tracks as training flights (synthesised, no ../shared/data)."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from prediction import identify, lstm
from prediction import real_flights as rf
from prediction import train as tr
from prediction.estimator import EstimatorConfig
from prediction.physics import DEFAULT, bounce, rollout
from prediction.track_eval import RecordedTrack

FRAME_S = 1 / 150
SUB = 8  # rollout steps per frame
SPIN = np.array([-60.0, -150.0, 40.0])


def synthetic(
    seed: int = 0, line: int = 1, jitter_s: float = 0.002, noise_m: float = 0.0005, spin: object = SPIN
) -> tuple[RecordedTrack, dict]:
    """A launcher-like flight flown by the physics model, sampled at 150 Hz with jittered stamps and
    noisy centres; and its truth (frame times, positions, velocities, spins, bounce)."""
    rng = np.random.default_rng(seed)
    cfg = replace(DEFAULT, dt_s=FRAME_S / SUB)
    p0 = np.array([1.0, rng.uniform(-0.3, 0.3), rng.uniform(0.25, 0.35)])
    v0 = np.array([rng.uniform(-6.5, -5.5), rng.uniform(-0.3, 0.3), rng.uniform(0.3, 1.0)])
    r = rollout(p0, v0, np.asarray(spin, dtype=float), duration_s=0.5, cfg=cfg)
    z, vz, t = r.pos[0, ::SUB, 2], r.vel[0, ::SUB, 2], r.times[::SUB]
    second = (t > r.bounce_t[0] + 0.05) & (z < 0.03) & (vz < 0)  # no second bounce: the model flies through
    keep = np.flatnonzero((r.pos[0, ::SUB, 0] > -1.9) & (np.cumsum(second) == 0))
    times = r.times[::SUB][keep]
    pos, vel, w = (a[0, ::SUB][keep] for a in (r.pos, r.vel, r.spin))
    stamps = times + rng.uniform(-jitter_s, jitter_s, size=times.size)
    track = RecordedTrack(
        t=stamps - stamps[0],
        pos=pos + rng.normal(0, noise_m, pos.shape),
        spin=np.asarray(spin),
        source_line=line,
    )
    truth = {
        "times": times - stamps[0], "pos": pos, "vel": vel, "spin": w,
        "bounce_t": float(r.bounce_t[0]) - stamps[0], "bounce_pos": r.bounce_pos[0],
        "rebound": r.bounce_vel_out[0], "vel_in": r.bounce_vel_in[0],
    }  # fmt: skip
    return track, truth


def synthetic_tracks(n: int) -> list[RecordedTrack]:
    """`n` synthetic tracks on lines 1..n, spins drawn around `SPIN`."""
    rng = np.random.default_rng(99)
    return [synthetic(seed=i, line=i + 1, spin=SPIN + rng.normal(0, 40, 3))[0] for i in range(n)]


def write_tracks(path, tracks: list[RecordedTrack]) -> None:  # type: ignore[no-untyped-def]
    """The tracks as a tracks file (JSON Lines, one per line, in order)."""
    rows = [
        json.dumps(
            {"t": t.t.tolist(), "pos": t.pos.tolist(), "spin": None if t.spin is None else t.spin.tolist()}
        )
        for t in tracks
    ]
    path.write_text("\n".join(rows) + "\n")


@pytest.fixture(scope="module")
def one():
    track, truth = synthetic()
    return track, truth, rf.flight(track), rf.flight(track, target="measured")


def test_the_bounce_is_found_where_the_model_bounced(one):
    """The recorded bounce (where the parabolas on each side meet) is within 1.5 ms and 5 mm of the
    model's, with jittered stamps and noisy centres."""
    _, truth, f, _ = one
    assert abs(f.bounce_t - truth["bounce_t"]) < 0.0015
    assert np.linalg.norm(f.bounce_pos[0:2] - truth["bounce_pos"][0:2]) < 0.005
    assert np.linalg.norm(f.rebound_vel - truth["rebound"]) < 0.15


def test_velocities_and_spins_are_finite_and_near_the_truth(one):
    """The fitted velocities are within 0.1 m/s of the model's away from the bounce; the measured target's
    spin is the measured spin before the bounce and the bounce model's after it; every array is finite."""
    track, truth, f, fm = one
    for g in (f, fm):
        for a in (g.vel, g.spin, g.pos, g.times, g.obs_t, g.obs_xyz):
            assert np.all(np.isfinite(a))
        assert math.isfinite(g.hit_t) and g.hit_t <= g.times[-1]
    away = np.abs(f.times - f.bounce_t) > 0.03
    err = np.linalg.norm(f.vel_smooth - truth["vel"], axis=1)[away]
    assert np.median(err) < 0.05 and err.max() < 0.15
    before = fm.times < fm.bounce_t
    np.testing.assert_allclose(fm.spin[before], np.repeat(track.spin[None], before.sum(), 0))
    _, w_out = bounce(truth["vel_in"][None], track.spin[None])
    np.testing.assert_allclose(fm.spin[~before][0], w_out[0], atol=15.0)
    # on the model's own flight the effective state is the true one, to the noise
    mid = np.flatnonzero(before)[:10]
    assert np.median(np.linalg.norm(f.vel[mid] - truth["vel"][mid], axis=1)) < 0.05
    assert np.median(np.linalg.norm(f.spin[mid] - truth["spin"][mid], axis=1)) < 40.0


def test_true_positions_follow_the_flight_on_frame_times(one):
    """`true_pos` is within 1.5 mm of the model's positions at the frame times, on each side of the bounce."""
    _, truth, f, _ = one
    errs = [np.linalg.norm(f.true_pos(t) - p) for t, p in zip(truth["times"], truth["pos"], strict=True)]
    assert np.median(errs) < 0.0008 and max(errs) < 0.003
    assert f.hit_t == pytest.approx(
        float(np.interp(-1.6, truth["pos"][::-1, 0], truth["times"][::-1])), abs=0.002
    )
    assert f.true_pos(f.times[-1] + 0.3)[0] < f.pos[-1, 0]  # the extension flies on


def test_glitches_and_a_hit_back_are_handled():
    """A 3 cm glitch does not bend the fitted velocities; the track ends where the ball turns toward +x."""
    track, truth = synthetic(seed=3)
    pos = np.array(track.pos)
    pos[20] += [0.03, 0.0, 0.02]
    n = len(pos)
    back = pos[n - 6 :] * 1.0
    back[:, 0] = pos[n - 7, 0] + 0.01 * np.arange(1, 7)  # hit back: x grows again
    pos = np.concatenate([pos[: n - 6], back])
    f = rf.flight(RecordedTrack(t=track.t, pos=pos, spin=track.spin, source_line=1))
    assert f is not None
    assert len(f.times) == n - 6
    near = np.abs(np.arange(len(f.times)) - 20) <= 4
    near &= np.abs(f.times - f.bounce_t) > 0.03
    assert np.max(np.linalg.norm(f.vel_smooth[near] - truth["vel"][: len(f.times)][near], axis=1)) < 0.15


def test_a_track_without_spin_or_too_short_is_not_usable():
    track, _ = synthetic()
    assert rf.flight(RecordedTrack(t=track.t, pos=track.pos, spin=None, source_line=1)) is None
    assert rf.flight(RecordedTrack(t=track.t[:8], pos=track.pos[:8], spin=track.spin, source_line=1)) is None


def test_the_split_is_the_identify_split():
    """Validation tracks are those `ttbot identify` holds out of the same file: `line N` by hash."""
    tracks = synthetic_tracks(3)
    tracks = [
        RecordedTrack(t=t.t, pos=t.pos, spin=t.spin, source_line=n)
        for t, n in zip(tracks, (4, 17, 40), strict=True)
    ]
    mask = rf.validation_mask(tracks)
    np.testing.assert_array_equal(mask, identify.split(["line 4", "line 17", "line 40"]))
    many = [
        RecordedTrack(t=[0.0, 1.0], pos=np.zeros((2, 3)), spin=None, source_line=i) for i in range(1, 201)
    ]
    assert 0.1 < rf.validation_mask(many).mean() < 0.3


def test_examples_from_real_flights_are_finite():
    """`train.extract` on adapted tracks gives finite flight targets and bounce examples before the bounce."""
    flights = rf.flights(synthetic_tracks(3))
    ex = tr.extract(flights, EstimatorConfig(), every=1)
    assert len(ex) > 60 and len(ex.bounce_idx) > 10
    for a in (ex.flight_x, ex.flight_y, ex.pure_x, ex.pure_y, ex.bounce_vout[ex.bounce_idx]):
        assert np.all(np.isfinite(a))
    # the model's own flights: the filter's error is what the targets hold, small in position
    assert np.median(np.abs(ex.flight_y[:, 0:3])) < 0.003


def test_position_space_targets_agree_with_the_state_targets():
    """On the model's own flights, the state-space targets pushed through the position-space Jacobians
    remove most of the physics model's error at the leads (flight and bounce networks)."""
    ex = tr.extract(rf.flights(synthetic_tracks(3)), EstimatorConfig(), every=1, leads=True)
    assert ex.lead_err is not None and ex.lead_jac is not None and ex.lead_mask is not None
    m = ex.lead_mask
    assert m.any() and np.all(np.isfinite(ex.lead_err[m])) and np.all(np.isfinite(ex.lead_jac[m]))
    fixed = ex.lead_err - np.einsum("nkci,ni->nkc", ex.lead_jac, ex.flight_y)
    before, after = (np.median(np.linalg.norm(a[m], axis=-1)) for a in (ex.lead_err, fixed))
    assert after < 0.5 * before and after < 0.003
    _, by, rows, lead = tr.bounce_set(ex, np.zeros_like(ex.flight_y), EstimatorConfig().physics, 0.8)
    assert lead is not None and len(rows) == len(by) > 10
    jac, err, mask = lead
    assert mask.any()
    fixed_b = err - np.einsum("mkci,mi->mkc", jac, by)
    before_b, after_b = (np.median(np.linalg.norm(a[mask], axis=-1)) for a in (err, fixed_b))
    assert after_b < 0.2 * before_b and after_b < 0.006


def test_a_thinned_flight_keeps_its_truth_and_gives_slower_windows(one):
    """`thinned`: every k-th observation, the truth untouched; its examples read windows of the same
    length in time as the full-rate flight's (the networks' window is rate-independent)."""
    _, _, f, _ = one
    g = rf.thinned(f, 3)
    np.testing.assert_array_equal(g.obs_t, f.obs_t[::3])
    np.testing.assert_array_equal(g.obs_xyz, f.obs_xyz[::3])
    for name in ("times", "pos", "vel", "spin", "smooth_pos"):
        assert getattr(g, name) is getattr(f, name)
    assert g.bounce_t == f.bounce_t and g.hit_t == f.hit_t
    full, slow = (tr.extract([x], EstimatorConfig(), every=1) for x in (f, g))
    assert 0 < len(slow) < len(full) / 2
    # the window's time offsets are the same whatever the rate (column 3 of the flight input), but for
    # its oldest step, padded by up to half a step where the track only just spans the window
    a, b = slow.flight_x[:, :, 3], full.flight_x[: len(slow), :, 3]
    np.testing.assert_allclose(a[:, 1:], b[:, 1:], atol=1e-6)
    np.testing.assert_allclose(a[:, 0], b[:, 0], atol=0.5 * lstm.WINDOW_DT_S + 1e-6)
