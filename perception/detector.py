"""Ball detection in one camera image: colour, background difference, ellipse fit.

The pipeline for one frame (the three cues of the seed paper, integrated):

1. Where to look: a region of interest (ROI) around the predicted pixel when
   a track exists; otherwise a coarse pass over the whole frame at reduced
   resolution (every `coarse_step`-th pixel) whose blobs seed ROIs.
2. Colour: HSV thresholding (`cv2.cvtColor`, `cv2.inRange`) with the
   configured range (orange or white balls, or whatever the user's ball is).
3. Background: a cheap difference image against a running-average
   background (`cv2.absdiff`, updated every `background_every` frames outside
   the ball with `cv2.accumulateWeighted`), ANDed with the colour mask, so a
   static orange object in the scene is not a ball. Only computed inside ROIs.
4. Shape: each external contour (`cv2.findContours`) is fitted with an
   ellipse (`cv2.fitEllipse`). A motion-blurred ball is a smear whose ellipse
   centre is the ball's centre at mid-exposure; a ball cut by the image
   border is fitted on the contour points off the border only, so its centre
   lies outside the cut. Blobs whose size, fill or elongation is wrong are
   rejected, and the reason is logged at debug level.

Each detection carries a quality score in [0, 1]: the product of its fill
(blob area over ellipse area), its colour fraction and, when a predicted
position is given, a proximity term.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, replace
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from ttbot.config import check, check_positive, check_range
from ttbot.errors import InputError

log = logging.getLogger(__name__)

Image = NDArray[np.uint8]


@dataclass(frozen=True, kw_only=True)
class DetectorConfig:
    """Ball detector settings.

    Attributes:
        hsv_low: lower HSV bound (OpenCV ranges: H in [0, 180), S and V in [0, 255]); orange by default.
            `BALL_COLOURS` holds named ranges (orange, white; `with_ball_colour`).
        hsv_high: upper HSV bound.
        min_radius_px: smallest accepted ball radius (ellipse semi-minor axis) [px].
        max_radius_px: largest accepted ball radius [px].
        max_elongation: largest accepted major/minor axis ratio (motion smears are elongated).
        min_fill: smallest accepted blob-area / ellipse-area ratio.
        roi_half_px: half side of the tracking ROI [px].
        coarse_step: subsampling of the full-frame search (1 = full resolution).
        use_background: AND the colour mask with a background difference.
        background_threshold: smallest grey level of the colour difference counted as foreground.
        background_alpha: running-average weight of each background update.
        background_every: update the background every this many frames.
        proximity_px: scale of the proximity term of the score [px].
        max_candidates: most candidates returned per frame.
    """

    hsv_low: tuple[int, int, int] = (5, 110, 90)
    hsv_high: tuple[int, int, int] = (28, 255, 255)
    min_radius_px: float = 1.5
    max_radius_px: float = 30.0
    max_elongation: float = 8.0
    min_fill: float = 0.6
    roi_half_px: int = 40
    coarse_step: int = 2
    use_background: bool = True
    background_threshold: int = 20
    background_alpha: float = 0.05
    background_every: int = 10
    proximity_px: float = 20.0
    max_candidates: int = 4

    def __post_init__(self) -> None:
        for name in ("hsv_low", "hsv_high"):
            v = tuple(getattr(self, name))
            check(
                len(v) == 3 and all(isinstance(x, int) and 0 <= x <= 255 for x in v),
                self,
                name,
                "three integers in [0, 255] (H, S, V)",
                v,
            )
            object.__setattr__(self, name, v)
        check_positive(self, "min_radius_px", "max_radius_px", "max_elongation", "proximity_px")
        check(
            self.max_radius_px > self.min_radius_px,
            self,
            "max_radius_px",
            "> min_radius_px",
            self.max_radius_px,
        )
        check_range(self, "min_fill", 0.0, 1.0)
        check_range(self, "background_alpha", 0.0, 1.0)
        for name, lo, hi in (
            ("roi_half_px", 4, 2000),
            ("coarse_step", 1, 8),
            ("background_threshold", 1, 255),
            ("background_every", 1, 100_000),
            ("max_candidates", 1, 100),
        ):
            v = getattr(self, name)
            check(isinstance(v, int) and lo <= v <= hi, self, name, f"an integer in [{lo}, {hi}]", v)


BALL_COLOURS: dict[str, tuple[tuple[int, int, int], tuple[int, int, int]]] = {
    # name: (hsv_low, hsv_high), OpenCV HSV ranges (H in [0, 180), S and V in [0, 255])
    "orange": (DetectorConfig.hsv_low, DetectorConfig.hsv_high),
    # white: unsaturated and bright; wide enough for a ball's shaded lower half and a warm light's tint.
    # The table's white lines and any white wall pass it too: the background difference removes them.
    "white": ((0, 0, 120), (180, 70, 255)),
}


def with_ball_colour(config: DetectorConfig, colour: str) -> DetectorConfig:
    """`config` with the HSV range of the named ball colour (a key of `BALL_COLOURS`)."""
    if colour not in BALL_COLOURS:
        raise InputError(f"ball colour {colour!r}: must be one of {sorted(BALL_COLOURS)}")
    low, high = BALL_COLOURS[colour]
    return replace(config, hsv_low=low, hsv_high=high)


@dataclass(frozen=True)
class Detection:
    """A ball candidate in one image.

    Attributes:
        u: centre column [px] (sub-pixel, distorted image).
        v: centre row [px].
        radius_px: ellipse semi-minor axis, the ball's apparent radius [px].
        elongation: major/minor axis ratio (1 for a still ball).
        score: quality in [0, 1].
        partial: the blob touches the image border.
    """

    u: float
    v: float
    radius_px: float
    elongation: float
    score: float
    partial: bool = False


class BallDetector:
    """Finds the ball in the images of one camera (it keeps that camera's background model)."""

    def __init__(self, config: DetectorConfig | None = None, name: str = "camera") -> None:
        self.config = config or DetectorConfig()
        self.name = name
        self._background: NDArray[np.float32] | None = None
        self._bg8: Image | None = None  # uint8 copies of the background, full and coarse resolution
        self._bg8_coarse: Image | None = None
        self._frames = 0
        self._low = np.array(self.config.hsv_low, dtype=np.uint8)
        self._high = np.array(self.config.hsv_high, dtype=np.uint8)

    def set_background(self, image: Image) -> None:
        """Use `image` (an empty scene, BGR) as the background model."""
        self._background = _check_image(image, self.name).astype(np.float32)
        self._refresh_background()

    def _refresh_background(self) -> None:
        assert self._background is not None
        s = self.config.coarse_step
        self._bg8 = np.clip(self._background + 0.5, 0, 255).astype(np.uint8)
        h, w = self._bg8.shape[:2]
        size = ((w + s - 1) // s, (h + s - 1) // s)
        self._bg8_coarse = np.asarray(cv2.resize(self._bg8, size, interpolation=cv2.INTER_NEAREST), np.uint8)

    def detect(self, image: Image, predicted: tuple[float, float] | None = None) -> list[Detection]:
        """Ball candidates in a BGR image, best first (empty when none).

        Args:
            image: HxWx3 uint8 BGR frame.
            predicted: predicted ball pixel (u, v) [px] to search around, or None for the full frame.
        """
        img = _check_image(image, self.name)
        cfg = self.config
        if self._background is None and cfg.use_background:
            self.set_background(img)
        h, w = img.shape[:2]
        if predicted is not None and np.all(np.isfinite(predicted)):
            seeds = [(float(predicted[0]), float(predicted[1]))]
        else:
            seeds = self._coarse_seeds(img)
            predicted = None
        found: list[Detection] = []
        for su, sv in seeds:
            x0, y0 = max(0, int(su) - cfg.roi_half_px), max(0, int(sv) - cfg.roi_half_px)
            x1, y1 = min(w, int(su) + cfg.roi_half_px + 1), min(h, int(sv) + cfg.roi_half_px + 1)
            if x1 - x0 < 3 or y1 - y0 < 3:
                continue
            for d in self._detect_roi(img, x0, y0, x1, y1, predicted):
                if all(math.hypot(d.u - o.u, d.v - o.v) > 1.0 for o in found):
                    found.append(d)
        found.sort(key=lambda d: -d.score)
        found = found[: cfg.max_candidates]
        self._update_background(img, found[0] if found else None)
        return found

    def _coarse_seeds(self, img: Image) -> list[tuple[float, float]]:
        """Centres [px] of coloured (and foreground) blobs found on a subsampled full frame."""
        s = self.config.coarse_step
        h, w = img.shape[:2]
        size = ((w + s - 1) // s, (h + s - 1) // s)
        small: Image = np.asarray(cv2.resize(img, size, interpolation=cv2.INTER_NEAREST), np.uint8)
        mask = cv2.inRange(cv2.cvtColor(small, cv2.COLOR_BGR2HSV), self._low, self._high)
        if self.config.use_background and self._bg8_coarse is not None:
            mask = cv2.bitwise_and(mask, self._foreground(small, self._bg8_coarse))
        n, _, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8)
        order = np.argsort(-stats[1:, cv2.CC_STAT_AREA]) + 1
        return [
            (float(centroids[i][0] * s), float(centroids[i][1] * s))
            for i in order[: 2 * self.config.max_candidates]
        ]

    def _foreground(self, img: Image, background: Image) -> Image:
        # the grey level of the colour difference: one OpenCV call, unlike a per-pixel channel maximum
        diff = cv2.cvtColor(cv2.absdiff(img, background), cv2.COLOR_BGR2GRAY)
        return np.asarray(cv2.inRange(diff, self.config.background_threshold, 255), np.uint8)

    def _detect_roi(
        self, img: Image, x0: int, y0: int, x1: int, y1: int, predicted: tuple[float, float] | None
    ) -> list[Detection]:
        """The balls among the blobs of the ROI [x0, x1) x [y0, y1) [px] (steps 2 to 4 of the module
        docstring)."""
        cfg = self.config
        roi = img[y0:y1, x0:x1]
        mask = cv2.inRange(cv2.cvtColor(roi, cv2.COLOR_BGR2HSV), self._low, self._high)
        if cfg.use_background and self._bg8 is not None:
            mask = cv2.bitwise_and(mask, self._foreground(roi, self._bg8[y0:y1, x0:x1]))
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        h, w = img.shape[:2]
        out = []
        for c in contours:
            d = self._blob(c, (x0, y0, x1, y1), (w, h), predicted)
            if d is not None:
                out.append(d)
        return out

    def _blob(
        self,
        c: cv2.typing.MatLike,
        box: tuple[int, int, int, int],
        size: tuple[int, int],
        predicted: tuple[float, float] | None,
    ) -> Detection | None:
        """The ball that contour `c` of the ROI `box` (x0, y0, x1, y1) [px] outlines in an image of
        `size` (w, h) [px], or None (the reason logged at debug level): too small, cut by the ROI, or
        of the wrong shape (`_rejection`)."""
        cfg = self.config
        x0, y0, x1, y1 = box
        w, h = size
        area = cv2.contourArea(c) + 0.5 * len(c)  # pixel area, not the polygon through pixel centres
        if area < math.pi * cfg.min_radius_px**2 * 0.5:
            return None
        pts = c.reshape(-1, 2) + (x0, y0)
        on_border = (pts[:, 0] <= 0) | (pts[:, 1] <= 0) | (pts[:, 0] >= w - 1) | (pts[:, 1] >= h - 1)
        if _cut_by_roi(pts, box, size):
            log.debug("%s: blob at (%.1f, %.1f) rejected: cut by the ROI", self.name, *pts.mean(axis=0))
            return None
        partial = bool(on_border.any())
        arc = pts[~on_border] if partial else pts
        if len(arc) < 5:
            log.debug(
                "%s: blob at (%.1f, %.1f) rejected: too few contour points", self.name, *pts.mean(axis=0)
            )
            return None
        cu, cv_, minor, major = _fit_shape(arc, partial)
        fill = area / (math.pi * minor * major)
        reason = self._rejection(cu, cv_, minor, major, fill, partial)
        if reason is not None:
            log.debug("%s: blob at (%.1f, %.1f) rejected: %s", self.name, *pts.mean(axis=0), reason)
            return None
        if not partial:
            # the area centroid is less noisy than the ellipse centre on a few-pixel blob
            m = cv2.moments(c)
            if m["m00"] > 0:
                cu, cv_ = x0 + m["m10"] / m["m00"], y0 + m["m01"] / m["m00"]
        score = min(1.0, fill) if not partial else 0.5
        if predicted is not None:
            d = math.hypot(cu - predicted[0], cv_ - predicted[1])
            score *= math.exp(-0.5 * (d / cfg.proximity_px) ** 2)
        return Detection(float(cu), float(cv_), float(minor), float(major / minor), float(score), partial)

    def _rejection(
        self, cu: float, cv_: float, minor: float, major: float, fill: float, partial: bool
    ) -> str | None:
        """Why a fitted blob (centre [px], semi-axes [px], fill [-]) is not a ball, or None: a failed fit,
        a radius out of range, too elongated, or too little of it filled (or in the frame, when cut by
        the image border)."""
        cfg = self.config
        reason = None
        if not (np.isfinite(cu) and np.isfinite(cv_) and np.isfinite(minor)):
            reason = "shape fit failed"
        elif minor < cfg.min_radius_px:
            reason = f"radius {minor:.1f} px < {cfg.min_radius_px}"
        elif minor > cfg.max_radius_px:
            reason = f"radius {minor:.1f} px > {cfg.max_radius_px}"
        elif major / minor > cfg.max_elongation:
            reason = f"elongation {major / minor:.1f} > {cfg.max_elongation}"
        if reason is None and not partial and fill < cfg.min_fill:
            reason = f"fill {fill:.2f} < {cfg.min_fill}"
        if reason is None and partial and fill < 0.4:
            reason = f"only {100 * fill:.0f} % of the ball in the frame"
        return reason

    def _update_background(self, img: Image, ball: Detection | None) -> None:
        cfg = self.config
        self._frames += 1
        if not cfg.use_background or self._background is None or self._frames % cfg.background_every:
            return
        keep = np.full(img.shape[:2], 255, dtype=np.uint8)
        if ball is not None:
            r = int(ball.radius_px * ball.elongation) + 4
            cv2.circle(keep, (int(round(ball.u)), int(round(ball.v))), r, 0, -1)
        cv2.accumulateWeighted(img, self._background, cfg.background_alpha, mask=keep)
        self._refresh_background()


def _cut_by_roi(pts: NDArray[Any], box: tuple[int, int, int, int], size: tuple[int, int]) -> bool:
    """Whether contour points `pts` [px] touch an edge of the ROI `box` (x0, y0, x1, y1) that is not
    the image's border (the image `size` (w, h)): the blob may go on outside the ROI."""
    x0, y0, x1, y1 = box
    w, h = size
    return bool(
        np.any(pts[:, 0] <= x0)
        and x0 > 0
        or np.any(pts[:, 1] <= y0)
        and y0 > 0
        or np.any(pts[:, 0] >= x1 - 1)
        and x1 < w
        or np.any(pts[:, 1] >= y1 - 1)
        and y1 < h
    )


def _fit_shape(arc: NDArray[Any], partial: bool) -> tuple[float, float, float, float]:
    """Centre (u, v) [px] and minor and major semi-axes [px] of a blob's contour points `arc`: an
    ellipse (`cv2.fitEllipse`), or for a ball cut by the image border (`partial`, `arc` the points off
    the border) a circle (an ellipse is ill-posed on a short arc)."""
    if partial:
        cu, cv_, rad = _fit_circle(arc.astype(np.float64))
        return cu, cv_, rad + 0.5, rad + 0.5
    (cu, cv_), (a1, a2), _ = cv2.fitEllipse(arc.astype(np.float32))
    minor, major = sorted((a1 / 2 + 0.5, a2 / 2 + 0.5))
    return cu, cv_, minor, major


def _fit_circle(pts: NDArray[np.float64]) -> tuple[float, float, float]:
    """Least-squares circle (u, v, r) [px] through points (N, 2): Kasa's algebraic fit.

    Solves `u^2 + v^2 + a u + b v + c = 0` in the least-squares sense; the
    centre is `(-a/2, -b/2)`, the radius `sqrt(a^2/4 + b^2/4 - c)`.
    """
    A = np.column_stack([pts, np.ones(len(pts))])
    rhs = -(pts**2).sum(axis=1)
    (a, b, c), *_ = np.linalg.lstsq(A, rhs, rcond=None)
    r2 = a * a / 4 + b * b / 4 - c
    return float(-a / 2), float(-b / 2), float(math.sqrt(r2)) if r2 > 0 else math.nan


def _check_image(image: object, name: str) -> Image:
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        shape = getattr(image, "shape", None)
        dtype = getattr(image, "dtype", type(image).__name__)
        raise InputError(f"camera {name}: frames must be HxWx3 uint8 BGR images, got {dtype} {shape}")
    return image
