"""Stereo calibration from checkerboard image pairs (Zhang's method, as OpenCV implements it).

Per camera: the board's inner corners (`cv2.findChessboardCorners`, refined
with `cv2.cornerSubPix`), then the intrinsics and distortion
(`cv2.calibrateCamera`, Z. Zhang, "A flexible new technique for camera
calibration", IEEE TPAMI 22(11), 2000). Per pair: the second camera's pose
relative to the first with the intrinsics held fixed (`cv2.stereoCalibrate`,
`CALIB_FIX_INTRINSIC`). Each step reports its RMS reprojection error [px].

A low RMS error does not make a calibration right: views that all hold the
board at one orientation (the same view again, or the board only moved) are
Zhang's degenerate configuration, where a board parallel to an earlier one
adds no constraint on the intrinsics, and the focal length and the baseline
come out anywhere at a fine RMS error. The result carries the spread of the
board's orientations (`tilt_spread_deg`) and a warning below `MIN_TILT_SPREAD_DEG`.

The board is given by its number of inner corners, COLS x ROWS (OpenCV's
`patternSize`: a board of 10 x 7 squares has 9 x 6 inner corners), and its
square size [m]. The rig written has the first camera at the world origin.

Image folders hold `left*.png|jpg` and `right*.png|jpg`; a left and a right
image pair up when their names agree after the prefix (`left03.png` with
`right03.png`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from perception.camera import Camera
from perception.rig import Rig
from perception.sequence import read_image
from ttbot.errors import InputError

FloatArray = NDArray[np.float64]
MIN_VIEWS = 3
# [deg]: the board's normals must spread at least this far over the views. On noise-free synthetic views
# the focal length comes out 7 % wrong at a spread of 3.6 deg and 1.5 % at 11 deg (0.6 % at 20 deg).
MIN_TILT_SPREAD_DEG = 10.0
_IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


@dataclass(frozen=True)
class CalibrationResult:
    """A calibrated stereo pair.

    Attributes:
        rig: the two cameras ("left" at the origin, "right" relative to it) and their pair.
        rms_px: RMS reprojection error [px] per camera and for the pair ("stereo").
        views: the image pairs used, by file name.
        skipped: file names not used and why.
        tilt_spread_deg: the largest angle between the board's normals in two views [deg]
            (`tilt_spread_deg`).
    """

    rig: Rig
    rms_px: dict[str, float]
    views: tuple[tuple[str, str], ...]
    skipped: tuple[str, ...]
    tilt_spread_deg: float

    @property
    def warning(self) -> str:
        """Why the views do not constrain the calibration, or '' when their tilts spread enough."""
        if self.tilt_spread_deg >= MIN_TILT_SPREAD_DEG:
            return ""
        return (
            f"the board's orientation varies by {self.tilt_spread_deg:.1f} deg over the {len(self.views)} "
            f"views (< {MIN_TILT_SPREAD_DEG:g} deg): they do not constrain the focal length and the "
            "baseline, whatever the RMS error; tilt the board in different directions"
        )

    @property
    def baseline_m(self) -> float:
        """Distance between the two optical centres [m]."""
        return float(np.linalg.norm(self.rig.cameras[1].centre - self.rig.cameras[0].centre))


def board_points(cols: int, rows: int, square_m: float) -> NDArray[np.float32]:
    """The inner corners in the board's frame [m] (N, 3), row by row, z = 0, OpenCV's corner order."""
    grid = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2).astype(np.float32)
    return np.hstack([grid * np.float32(square_m), np.zeros((len(grid), 1), np.float32)])


def find_corners(image: NDArray[np.uint8], cols: int, rows: int) -> NDArray[np.float32] | None:
    """The board's inner corners [px] (N, 1, 2) refined to sub-pixel, or None if the board is not found."""
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    ok, corners = cv2.findChessboardCorners(gray, (cols, rows), flags=flags)
    if not ok:
        return None
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
    return np.asarray(cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1), criteria), np.float32)


def tilt_spread_deg(rvecs: Sequence[object]) -> float:
    """The largest angle [deg] between the board's normals in two views, from the views' board-to-camera
    rotations (Rodrigues vectors, as `cv2.calibrateCamera` returns them).

    Z. Zhang (2000), section "Degenerate configurations": a board parallel to its pose in another view
    gives that view's homography no new constraint on the intrinsics; a spread of zero is one view.
    """
    normals = np.array([cv2.Rodrigues(np.asarray(r, np.float64))[0][:, 2] for r in rvecs])
    cosines = np.clip(normals @ normals.T, -1.0, 1.0)
    return float(np.degrees(np.arccos(cosines.min())))


def parse_board(text: str) -> tuple[int, int]:
    """'9x6' -> (9, 6) inner corners; errors say what is expected."""
    try:
        cols, rows = (int(x) for x in text.lower().split("x"))
    except ValueError as exc:
        raise InputError(f"--board {text!r}: must be COLSxROWS inner corners, e.g. 9x6") from exc
    if cols < 2 or rows < 2:
        raise InputError(f"--board {text!r}: needs at least 2x2 inner corners")
    return cols, rows


def pair_files(folder: str | Path) -> list[tuple[Path, Path]]:
    """The (left, right) image files of `folder`, paired by the name after the prefix; errors name files."""
    d = Path(folder)
    if not d.is_dir():
        raise InputError(f"--images {d}: not a directory")

    def side(prefix: str) -> dict[str, Path]:
        return {
            p.name[len(prefix) :].rsplit(".", 1)[0]: p
            for p in sorted(d.iterdir())
            if p.name.startswith(prefix) and p.suffix.lower() in _IMAGE_SUFFIXES
        }

    left, right = side("left"), side("right")
    if not left or not right:
        raise InputError(
            f"{d}: needs left*.png|jpg and right*.png|jpg images; found {len(left)} left, {len(right)} right"
        )
    unmatched = sorted(
        [left[k].name for k in left.keys() - right.keys()]
        + [right[k].name for k in right.keys() - left.keys()]
    )
    if unmatched:
        raise InputError(
            f"{d}: images without a partner (left03.png pairs with right03.png): {', '.join(unmatched)}"
        )
    return [(left[k], right[k]) for k in sorted(left)]


@dataclass
class _Views:
    """The views with the board found in both images: per view the board's points and each camera's
    corners, the names of the pairs used and of the images skipped (and why), and the image size."""

    objs: list[NDArray[np.float32]] = field(default_factory=list)
    pts_l: list[NDArray[np.float32]] = field(default_factory=list)
    pts_r: list[NDArray[np.float32]] = field(default_factory=list)
    used: list[tuple[str, str]] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    size: tuple[int, int] | None = None

    def check_size(self, img: NDArray[np.uint8], name: str) -> None:
        """Take the first image's size; `InputError` for a later image of another size."""
        s = img.shape[1::-1]
        if self.size is None:
            self.size = s
        elif s != self.size:
            w, h = self.size
            raise InputError(f"{name}: image size {s[0]}x{s[1]} differs from the first image's {w}x{h}")


def _find_boards(
    left: Sequence[NDArray[np.uint8]],
    right: Sequence[NDArray[np.uint8]],
    names: Sequence[tuple[str, str]],
    cols: int,
    rows: int,
    square_m: float,
) -> _Views:
    """The board's corners in each image pair (a pair is skipped where either image lacks the board);
    `InputError` for images of different sizes or fewer than `MIN_VIEWS` pairs with the board."""
    obj = board_points(cols, rows, square_m)
    views = _Views()
    for (img_l, img_r), (nl, nr) in zip(zip(left, right, strict=True), names, strict=True):
        for img, n in ((img_l, nl), (img_r, nr)):
            views.check_size(img, n)
        cl, cr = find_corners(img_l, cols, rows), find_corners(img_r, cols, rows)
        missing = [n for c, n in ((cl, nl), (cr, nr)) if c is None]
        if cl is None or cr is None:
            views.skipped.extend(f"{n}: no {cols}x{rows} board found" for n in missing)
            continue
        views.objs.append(obj)
        views.pts_l.append(cl)
        views.pts_r.append(cr)
        views.used.append((nl, nr))
    if len(views.used) < MIN_VIEWS:
        why = "; ".join(views.skipped) or "no images"
        raise InputError(
            f"calibration: the board was found in {len(views.used)} image pairs, need >= {MIN_VIEWS} ({why})"
        )
    return views


def _stereo_rig(views: _Views, trigger_hz: float) -> tuple[Rig, dict[str, float], Sequence[object]]:
    """Each camera's intrinsics (`cv2.calibrateCamera`), then the right camera's pose relative to the
    left with those held (`cv2.stereoCalibrate`): the rig, the RMS errors [px] and the left camera's
    board rotations."""
    objs, pts_l, pts_r, size = views.objs, views.pts_l, views.pts_r, views.size
    assert size is not None
    # k3 stays 0: with a few views it trades off against k1, k2 and drifts (k1 k2 p1 p2 suit most lenses)
    flags = cv2.CALIB_FIX_K3
    rms_l, K_l, d_l, rvecs, _ = cv2.calibrateCamera(objs, pts_l, size, None, None, flags=flags)
    rms_r, K_r, d_r, _, _ = cv2.calibrateCamera(objs, pts_r, size, None, None, flags=flags)
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-6)
    rms_s, K_l, d_l, K_r, d_r, R, T, _, _ = cv2.stereoCalibrate(
        objs, pts_l, pts_r, K_l, d_l, K_r, d_r, size, criteria=criteria, flags=cv2.CALIB_FIX_INTRINSIC
    )
    w, h = int(size[0]), int(size[1])
    cams = (
        Camera(name="left", width=w, height=h, K=_f64(K_l), dist=_f64(d_l).ravel()[:5]),
        Camera(
            name="right",
            width=w,
            height=h,
            K=_f64(K_r),
            dist=_f64(d_r).ravel()[:5],
            R=_f64(R),
            t=_f64(T).ravel(),
        ),
    )
    rig = Rig(cameras=cams, pairs=(("left", "right"),), trigger_hz=trigger_hz)
    return rig, {"left": float(rms_l), "right": float(rms_r), "stereo": float(rms_s)}, rvecs


def calibrate_pair(
    left: Sequence[NDArray[np.uint8]],
    right: Sequence[NDArray[np.uint8]],
    cols: int,
    rows: int,
    square_m: float,
    names: Sequence[tuple[str, str]] | None = None,
    trigger_hz: float = 200.0,
) -> CalibrationResult:
    """Calibrate a stereo pair from synchronised checkerboard views (lists of BGR or grey images).

    Raises:
        InputError: images of different sizes, or fewer than `MIN_VIEWS` pairs with the board found in both
            (the message lists the images where it was not found).
    """
    if len(left) != len(right):
        raise InputError(f"calibration: {len(left)} left images but {len(right)} right images")
    if not (math.isfinite(square_m) and square_m > 0):
        raise InputError(f"--square {square_m}: the square size must be a finite number > 0 [m]")
    names = list(names) if names is not None else [(f"left[{i}]", f"right[{i}]") for i in range(len(left))]
    views = _find_boards(left, right, names, cols, rows, square_m)
    rig, rms, rvecs = _stereo_rig(views, trigger_hz)
    # the left camera's view of the boards: the right one sees the same boards, turned by the fixed R
    return CalibrationResult(rig, rms, tuple(views.used), tuple(views.skipped), tilt_spread_deg(rvecs))


def _f64(a: ArrayLike) -> FloatArray:
    return np.asarray(a, dtype=np.float64)


def calibrate_folder(folder: str | Path, cols: int, rows: int, square_m: float) -> CalibrationResult:
    """Calibrate from the `left*`/`right*` image pairs of `folder` (see the module docstring)."""
    files = pair_files(folder)
    left = [read_image(a) for a, _ in files]
    right = [read_image(b) for _, b in files]
    return calibrate_pair(left, right, cols, rows, square_m, [(a.name, b.name) for a, b in files])
