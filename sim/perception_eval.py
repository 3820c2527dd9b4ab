"""Perception evaluation: simulated flights through the synthetic cameras and the real tracker.

For each flight (times [s], centres [m], velocities [m/s]), the rig is
triggered at its rate; the cameras (`drawn` or `rendered` images, or
`projected` pixels) see the ball at each trigger and the `perception.Tracker`
turns them into observations, compared with the truth:

- `detection_rate`: camera frames where the tracker used a pixel within
  `hit_px` of the true centre, over the camera frames whose true centre lay
  in the image while the camera's stereo partner saw it too (a ball seen by
  one camera of a pair alone cannot be placed in 3D, so it is not counted).
- `false_positive_rate`: pixels the tracker used that were farther than
  `hit_px` from the true centre (a ball cut by the border whose centre is
  just off the image still counts as found), over all pixels it used.
- `rms_3d_error_mm`, `median_3d_error_mm`: 3D error of the observations over
  the robot's half (true x in [-1.37, 0] m); `rms_3d_error_all_mm` over all.
- `median_px_error`: over the correct detections.
- `fusion`: the same 3D figures for each fusion rule, from the same pairs.
- `mean_nees`: the mean normalised estimation error squared,
  `e^T Sigma^-1 e`, of the observations: 3 when the reported covariances
  match the errors, less when they are conservative.

Each flight is cut once it is 0.4 m behind the robot's end line. The
tracker learns each scene's background from one empty frame first (a
capture before the serve).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from perception.fusion import FUSION_RULES, fuse
from perception.rig import Rig
from perception.tracker import Tracker, TrackerConfig
from prediction.table import HALF_LENGTH_M
from sim.cameras import SyntheticCameraConfig, SyntheticCameras

FloatArray = NDArray[np.float64]
CUT_X_M = -HALF_LENGTH_M - 0.4  # [m]


@dataclass(frozen=True)
class Trajectory:
    """A ball flight sampled in time: times [s] (K,), centres [m] (K, 3), velocities [m/s] (K, 3)."""

    times: FloatArray
    pos: FloatArray
    vel: FloatArray

    def at(self, t: float) -> tuple[FloatArray, FloatArray]:
        """Centre [m] and velocity [m/s] at time t [s], linearly interpolated."""
        p = np.array([np.interp(t, self.times, self.pos[:, i]) for i in range(3)])
        v = np.array([np.interp(t, self.times, self.vel[:, i]) for i in range(3)])
        return p, v


def _stats(errors_m: Sequence[float]) -> dict[str, float | None]:
    if not errors_m:
        return {"rms_3d_error_mm": None, "median_3d_error_mm": None}
    e = 1000.0 * np.asarray(errors_m)
    return {"rms_3d_error_mm": float(np.sqrt(np.mean(e**2))), "median_3d_error_mm": float(np.median(e))}


class _Evaluation:
    """One evaluation under way: `rig`'s synthetic cameras in `mode`, the tracker, and the tallies of
    the figures of the module docstring."""

    def __init__(self, rig: Rig, mode: str, cams: SyntheticCameras, tracker: Tracker, hit_px: float) -> None:
        self.rig, self.mode, self.cams, self.tracker, self.hit_px = rig, mode, cams, tracker, hit_px
        self.partners = {c: [b if a == c else a for a, b in rig.pairs if c in (a, b)] for c in rig.names}
        self.visible = self.used = self.correct = self.false = self.frames = self.observed = 0
        self.px_err: list[float] = []  # [px]
        self.err_half: list[float] = []  # [m]
        self.err_all: list[float] = []  # [m]
        self.nees: list[float] = []
        self.fusion_half: dict[str, list[float]] = {r: [] for r in FUSION_RULES}  # [m]

    def new_flight(self, k: int) -> None:
        """Before flight `k`: a new scene (drawn, after the first), whose empty frames the tracker's
        detectors learn as their background; the tracker forgets the last flight."""
        if self.mode == "drawn":
            if k:
                self.cams.new_scene()
            for name, bg in self.cams.backgrounds().items():
                self.tracker.detectors[name].set_background(bg)
        elif self.mode == "rendered":
            assert self.cams._renderer is not None
            for name, bg in self.cams._renderer.render_empty().items():
                self.tracker.detectors[name].set_background(bg)
        self.tracker.reset()

    def frame(self, t: float, seq: int, pos: FloatArray, vel: FloatArray) -> None:
        """The trigger `seq` at `t` [s], the ball at `pos` [m] moving at `vel` [m/s]: the cameras see it,
        the tracker places it, and the pixels it used and its observation are scored."""
        self.frames += 1
        truth = self.cams.truth(pos)
        centre = {c.name: c.project(pos)[0] for c in self.rig.cameras}
        if self.mode == "projected":
            obs = self.tracker.process_pixels(t, seq, self.cams.pixels(t, pos, vel))
        else:
            obs = self.tracker.process(t, seq, dict(self.cams.frames(t, pos, vel)))
        stereo_seen = {
            name: truth[name] is not None and any(truth[o] is not None for o in self.partners[name])
            for name in truth
        }
        self.visible += sum(stereo_seen.values())
        self._score_pixels(centre, stereo_seen)
        if obs is not None:
            self._score_observation(obs.xyz, obs.cov, pos)

    def _score_pixels(self, centre: dict[str, FloatArray], stereo_seen: dict[str, bool]) -> None:
        """Each pixel the tracker used: false if over `hit_px` [px] from the true `centre`, correct
        (with its error [px]) if not and the ball was in stereo view of that camera."""
        for name, uv in self.tracker.last.pixels.items():
            self.used += 1
            c = centre[name]
            d = math.hypot(uv[0] - c[0], uv[1] - c[1]) if np.all(np.isfinite(c)) else math.inf
            if d > self.hit_px:
                self.false += 1
            elif stereo_seen[name]:
                self.correct += 1
                self.px_err.append(d)

    def _score_observation(self, xyz: FloatArray, cov: FloatArray, pos: FloatArray) -> None:
        """An observation `xyz` [m] (covariance `cov` [m^2]) of the ball at `pos` [m]: its 3D error and
        NEES, and over the robot's half the error of each fusion rule on the same pairs."""
        self.observed += 1
        e = float(np.linalg.norm(xyz - pos))
        self.err_all.append(e)
        self.nees.append(float((xyz - pos) @ np.linalg.solve(cov, xyz - pos)))
        if -HALF_LENGTH_M <= pos[0] <= 0.0:
            self.err_half.append(e)
            pts = list(self.tracker.last.pair_points.values())
            for rule in FUSION_RULES:
                self.fusion_half[rule].append(float(np.linalg.norm(fuse(pts, rule)[0] - pos)))

    def figures(self, flights: int, tracker_config: TrackerConfig | None) -> dict[str, Any]:
        """The figures of the module docstring over the `flights` flown."""
        out: dict[str, Any] = {
            "mode": self.mode,
            "flights": flights,
            "frames": self.frames,
            "observations": self.observed,
        }
        out.update(_stats(self.err_half))
        out["rms_3d_error_all_mm"] = _stats(self.err_all)["rms_3d_error_mm"]
        out["median_px_error"] = float(np.median(self.px_err)) if self.px_err else None
        out["mean_nees"] = float(np.mean(self.nees)) if self.nees else None
        out["detection_rate"] = self.correct / self.visible if self.visible else None
        out["false_positive_rate"] = self.false / self.used if self.used else 0.0
        out["camera_frames_with_ball"] = self.visible  # in view of the camera and of a stereo partner
        out["fusion"] = {rule: _stats(v) for rule, v in self.fusion_half.items()}
        out["tracker_fusion"] = (tracker_config or TrackerConfig()).fusion
        return out


def evaluate(
    rig: Rig,
    mode: str,
    flights: Sequence[Trajectory],
    seed: int = 0,
    tracker_config: TrackerConfig | None = None,
    camera_config: SyntheticCameraConfig | None = None,
    model: Any = None,
    hit_px: float = 3.0,
) -> dict[str, Any]:
    """Fly `flights` through `rig`'s synthetic cameras in `mode`; the figures of the module docstring."""
    cams = SyntheticCameras(rig, mode, seed, camera_config, model)
    run = _Evaluation(rig, mode, cams, Tracker(rig, tracker_config), hit_px)
    dt = 1.0 / rig.trigger_hz
    seq = 0
    try:
        for k, fl in enumerate(flights):
            run.new_flight(k)
            for t in np.arange(fl.times[0], fl.times[-1] + 1e-9, dt):
                pos, vel = fl.at(float(t))
                if pos[0] < CUT_X_M:
                    break
                seq += 1
                run.frame(float(t), seq, pos, vel)
    finally:
        cams.close()
    return run.figures(len(flights), tracker_config)


def launcher_flights(
    n: int, seed: int, distribution: str = "amateur", sample_dt_s: float = 0.005
) -> list[Trajectory]:
    """`n` incoming balls of the launcher's `distribution`, flown in the MuJoCo world (`sim.flight.fly`)."""
    from sim.flight import fly
    from sim.launcher import launch

    out = []
    for ball in launch(distribution, n, seed):
        f = fly(ball, sample_dt_s=sample_dt_s)
        out.append(Trajectory(np.asarray(f.times), np.asarray(f.pos), np.asarray(f.vel)))
    return out
