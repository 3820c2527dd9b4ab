"""`Tracker`: synchronised frames (or detected pixels) in, one fused `BallObservation` out.

Per trigger (time t [s], sequence number seq):

1. Predict the ball from the last observations (constant velocity plus
   gravity) and project it into each camera: that pixel centres the
   detector's ROI. With no recent track the detector searches the full frame.
2. Detect ball candidates in every camera that delivered a frame.
3. For each stereo pair whose two cameras both have candidates, triangulate
   every combination and keep the one that best agrees with the epipolar
   geometry (reprojection error), the ball's size (the apparent radius the
   triangulated depth implies, and a length no longer than the fastest ball's
   smear over the exposure: longer is an orange object, or the ball merged
   with one; a blob cut by the image border, whose size says little, costs
   as much as the largest size error accepted) and the predicted position.
   A pair with a camera missing gives no point: one view alone is not a 3D
   result.
4. Fuse the pairs' points (`perception.fusion`, inverse covariance by
   default) into a `BallObservation`.
"""

from __future__ import annotations

import itertools
import logging
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from perception.detector import BallDetector, Detection, DetectorConfig
from perception.fusion import FUSION_RULES, PairPoint, fuse
from perception.observation import BallObservation
from perception.rig import Rig
from perception.triangulation import triangulate
from ttbot.config import check, check_positive
from ttbot.errors import InputError, PerceptionError

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]
_GRAVITY = np.array([0.0, 0.0, -9.81])  # [m/s^2]


@dataclass(frozen=True, kw_only=True)
class TrackerConfig:
    """Tracker settings.

    Attributes:
        detector: the per-camera detector settings.
        sigma_px: pixel noise of a detected centre, propagated into the covariance [px].
        fusion: "covariance" (inverse-covariance weights) or "depth" (the paper's 1/Z weights).
        max_reprojection_px: largest RMS reprojection error of an accepted stereo match [px].
        radius_tolerance: accepted relative difference between the measured and the expected radius
            (correct detections measure +5 to +23 % in `drawn` images, -7 to +4 % in `rendered` ones;
            widen it for a segmentation that thins or swells the ball more).
        ball_radius_m: the ball's radius [m].
        gate_m: largest distance of an accepted point from the predicted position [m].
        track_timeout_s: the track is dropped (full-frame search) after this long without a point [s].
        min_speed_mps: a track slower than this between its first two points is not a ball in flight
            (a still or drifting orange object that happens to match in stereo) [m/s]: it is dropped, and
            points within `gate_m` of where it was are refused until `reset`, so that it cannot gate
            out the ball.
        max_ball_speed_mps: the fastest ball expected [m/s]. A blob whose major semi-axis is longer
            than the expected radius plus half the smear at this speed over the rig's `exposure_s`,
            with `radius_tolerance` on top, is not the ball alone: an orange object, or the ball
            merged with one in that image. The match is refused (no point from that pair) rather
            than placed at the merged blob's centre, centimetres off.
    """

    detector: DetectorConfig = field(default_factory=DetectorConfig)
    sigma_px: float = 0.3
    fusion: str = "covariance"
    max_reprojection_px: float = 3.0
    radius_tolerance: float = 0.4
    ball_radius_m: float = 0.020
    gate_m: float = 0.4
    track_timeout_s: float = 0.03
    min_speed_mps: float = 1.0
    max_ball_speed_mps: float = 30.0

    def __post_init__(self) -> None:
        check_positive(
            self,
            "sigma_px",
            "max_reprojection_px",
            "radius_tolerance",
            "ball_radius_m",
            "gate_m",
            "track_timeout_s",
            "min_speed_mps",
            "max_ball_speed_mps",
        )
        check(self.fusion in FUSION_RULES, self, "fusion", f"one of {FUSION_RULES}", self.fusion)


@dataclass(frozen=True)
class FrameResult:
    """What the tracker saw at one trigger (kept for evaluation and debugging).

    Attributes:
        pixels: the chosen pixel (u, v) [px] per camera that took part in a stereo match.
        pair_points: the point of each matched pair, by pair.
    """

    pixels: dict[str, tuple[float, float]]
    pair_points: dict[tuple[str, str], PairPoint]


class Tracker:
    """Turns synchronised frames of a `Rig` into ball observations in the world frame."""

    def __init__(self, rig: Rig, config: TrackerConfig | None = None) -> None:
        self.rig = rig
        self.config = config or TrackerConfig()
        self.detectors = {c.name: BallDetector(self.config.detector, c.name) for c in rig.cameras}
        self.last: FrameResult = FrameResult({}, {})
        self._track: list[tuple[float, FloatArray]] = []
        self._still: list[FloatArray] = []  # where tracks that did not move were [m] (`min_speed_mps`)
        # the longest smear's half length per pixel of ball radius: the ball moves its own radius
        # (expected_px at that depth) per ball_radius_m travelled
        c = self.config
        self._half_smear = 0.5 * c.max_ball_speed_mps * rig.exposure_s / c.ball_radius_m

    def reset(self) -> None:
        """Forget the track and the still points (the next frame is searched in full)."""
        self._track.clear()
        self._still.clear()

    def predicted_position(self, t: float) -> FloatArray | None:
        """The ball's predicted position [m] at time t [s] from the track, or None without a recent track."""
        if not self._track or t - self._track[-1][0] > self.config.track_timeout_s:
            return None
        t1, x1 = self._track[-1]
        if len(self._track) < 2:
            return x1
        t0, x0 = self._track[-2]
        v = (x1 - x0) / max(t1 - t0, 1e-6) + 0.5 * _GRAVITY * (t1 - t0)
        dt = t - t1
        return x1 + v * dt + 0.5 * _GRAVITY * dt * dt

    def process(
        self, t: float, seq: int, frames: dict[str, NDArray[np.uint8] | None]
    ) -> BallObservation | None:
        """Detect, match and fuse the frames of one trigger; None when no pair sees the ball.

        Args:
            t: trigger time [s] (mid-exposure).
            seq: frame sequence number.
            frames: BGR image per camera name; None (or absent) for a camera whose frame is missing.
        """
        self._check_names(frames)
        pred = self.predicted_position(t)
        cands: dict[str, list[Detection]] = {}
        for cam in self.rig.cameras:
            img = frames.get(cam.name)
            if img is None:
                continue
            px = None
            if pred is not None:
                uv = cam.project(pred)
                if cam.in_view(uv)[0]:
                    px = (float(uv[0, 0]), float(uv[0, 1]))
            found = self.detectors[cam.name].detect(img, px)
            if not found and px is not None:
                found = self.detectors[cam.name].detect(img, None)
            if found:
                cands[cam.name] = found
        return self._observe(t, seq, cands, pred)

    def process_pixels(
        self, t: float, seq: int, pixels: dict[str, tuple[float, float] | None]
    ) -> BallObservation | None:
        """Like `process`, from already detected ball pixels (u, v) [px] per camera (None when not seen)."""
        self._check_names(pixels)
        cands = {}
        for name, uv in pixels.items():
            if uv is None:
                continue
            u, v = float(uv[0]), float(uv[1])
            if not (math.isfinite(u) and math.isfinite(v)):
                raise InputError(f"Tracker.process_pixels: camera {name}: pixel {uv} is not finite")
            cands[name] = [Detection(u, v, math.nan, 1.0, 1.0)]
        return self._observe(t, seq, cands, self.predicted_position(t))

    def _check_names(self, per_camera: dict) -> None:
        unknown = sorted(set(per_camera) - set(self.rig.names))
        if unknown:
            raise InputError(f"Tracker: unknown cameras {unknown}; the rig has {list(self.rig.names)}")

    def _observe(
        self, t: float, seq: int, cands: dict[str, list[Detection]], pred: FloatArray | None
    ) -> BallObservation | None:
        cfg = self.config
        pair_points: dict[tuple[str, str], PairPoint] = {}
        pixels: dict[str, tuple[float, float]] = {}
        for a, b in self.rig.pairs:
            if a not in cands or b not in cands:
                continue
            best = self._match(a, b, cands[a], cands[b], pred)
            if best is not None:
                point, da, db = best
                pair_points[(a, b)] = point
                pixels[a], pixels[b] = (da.u, da.v), (db.u, db.v)
        self.last = FrameResult(pixels, pair_points)
        if not pair_points:
            return None
        xyz, cov = fuse(list(pair_points.values()), cfg.fusion)
        if pred is None:  # no recent track: this point starts a new one
            self._track.clear()
        if len(self._track) == 1 and self._still_since(self._track[0], (t, xyz)):
            self._still.append(xyz)
            self._track.clear()
            return None
        self._track = [*self._track[-1:], (t, xyz)]
        return BallObservation(t=float(t), seq=int(seq), xyz=xyz, cov=cov, cameras=tuple(sorted(pixels)))

    def _still_since(self, first: tuple[float, FloatArray], now: tuple[float, FloatArray]) -> bool:
        """Whether a new track's first two points, (t [s], xyz [m]) each, moved slower than a ball."""
        dt = now[0] - first[0]
        return dt > 0 and float(np.linalg.norm(now[1] - first[1])) < self.config.min_speed_mps * dt

    def _match(
        self, a: str, b: str, ca: list[Detection], cb: list[Detection], pred: FloatArray | None
    ) -> tuple[PairPoint, Detection, Detection] | None:
        cfg = self.config
        cam_a, cam_b = self.rig.camera(a), self.rig.camera(b)
        best: tuple[float, PairPoint, Detection, Detection] | None = None
        for da, db in itertools.product(ca, cb):
            try:
                tri = triangulate(cam_a, cam_b, (da.u, da.v), (db.u, db.v), cfg.sigma_px)
            except PerceptionError:
                continue
            if tri.reprojection_px > cfg.max_reprojection_px:
                log.debug("%s/%s: match rejected: reprojection %.1f px", a, b, tri.reprojection_px)
                continue
            if any(float(np.linalg.norm(tri.xyz - p)) <= cfg.gate_m for p in self._still):
                continue  # where a track stood still: not the ball
            cost = tri.reprojection_px / cfg.max_reprojection_px
            ok = True
            for cam, d in ((cam_a, da), (cam_b, db)):
                if math.isnan(d.radius_px):
                    continue
                if d.partial:  # cut by the border, its size says little: it costs as the worst size taken
                    cost += 1.0
                    continue
                expected = float(cam.ball_radius_px(tri.xyz, cfg.ball_radius_m)[0])
                rel = abs(d.radius_px - expected) / expected
                longest = expected * (1.0 + self._half_smear) * (1.0 + cfg.radius_tolerance)
                ok &= rel <= cfg.radius_tolerance and d.radius_px * d.elongation <= longest
                cost += rel / cfg.radius_tolerance
            if pred is not None:
                dist = float(np.linalg.norm(tri.xyz - pred))
                ok &= dist <= cfg.gate_m
                cost += dist / cfg.gate_m
            if not ok:
                log.debug(
                    "%s/%s: match at %s rejected: radius, length or distance to the track",
                    a, b, tri.xyz.round(3),
                )  # fmt: skip
            elif best is None or cost < best[0]:
                best = (cost, PairPoint(tri.xyz, tri.cov, tri.depth_m), da, db)
        return None if best is None else best[1:]
