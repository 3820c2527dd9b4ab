"""Recorded camera footage: image sequences and videos, read frame by frame, and their background.

A sequence is image files (PNG, JPG, BMP, TIFF: 8-bit colour or greyscale, greyscale read as BGR),
a folder of them (in natural order: `frame2` before `frame10`), a glob pattern (`rec/left_*.png`)
or one video that `cv2.VideoCapture` reads. Frames are read when they are used, never all at once,
so a long recording does not have to fit in memory; a video is decoded once to count its frames.

The background of a scene without its ball, for `BallDetector.set_background`:

- `median`: the per-pixel median of up to `MEDIAN_FRAMES` frames spread evenly over the sequence,
  so a ball that moves (one present in the first frame too) is not in it.
- `first`: the first frame (a capture of the empty scene before the serve).
- an image file of the empty scene.

`SceneBackground` follows global lighting changes (a camera's auto exposure, mains flicker, a
light switched on): before each frame it measures the per-channel gain of the frame against the
background (the median of the pixel ratios on a coarse grid, which a ball or a person crossing
part of the view does not move) and, when it has changed by more than `gain_tolerance`, hands the
detector the background scaled by that gain, so an unchanged scene does not turn into foreground.
"""

from __future__ import annotations

import glob
import re
from collections.abc import Iterator, Sequence
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from perception.detector import BallDetector
from ttbot.errors import InputError

Image = NDArray[np.uint8]
IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
VIDEO_EXTENSIONS = (".avi", ".mp4", ".mov", ".mkv", ".m4v", ".mpg", ".mpeg", ".webm", ".wmv")
MEDIAN_FRAMES = 25  # frames in a median background
BACKGROUNDS = ("median", "first", "none")  # or an image file


def natural_key(path: Path) -> list[object]:
    """Sort key of a file name with its digit runs compared as numbers (`f2.png` before `f10.png`)."""
    return [int(s) if s.isdigit() else s.lower() for s in re.split(r"(\d+)", path.name)]


class FrameSequence:
    """The frames of one recording, in order: image files or one video.

    Attributes:
        source: what the user named (a folder, a pattern, a video, or the first image file).
        names: the file name of each frame (image files), or the video's file name for every frame.
        files: the path of each image file as listed (empty for a video).
        shape: (height, width) [px] of every frame.
    """

    def __init__(self, source: str, images: Sequence[Path] = (), video: Path | None = None) -> None:
        self.source = source
        self._images = list(images)
        self._video = video
        self._count = len(self._images) if video is None else _count_video_frames(video)
        if self._count == 0:
            raise InputError(f"{source}: no frames")
        first = self.read([0])[0]
        self.shape: tuple[int, int] = (int(first.shape[0]), int(first.shape[1]))
        self.greyscale = bool(
            np.array_equal(first[..., 0], first[..., 1]) and np.array_equal(first[..., 1], first[..., 2])
        )
        self.names = [p.name for p in self._images] if video is None else [video.name] * self._count
        self.files = [str(p) for p in self._images]

    def __len__(self) -> int:
        return self._count

    def __iter__(self) -> Iterator[Image]:
        """The frames in order (BGR uint8)."""
        if self._video is None:
            for p in self._images:
                yield self._check(read_image(p), str(p))
            return
        cap = _open_video(self._video)
        try:
            for k in range(self._count):
                ok, frame = cap.read()
                if not ok:
                    raise InputError(f"{self._video}: frame {k} cannot be decoded (the video ends early)")
                yield self._check(_uint8(frame), f"{self._video} frame {k}")
        finally:
            cap.release()

    def read(self, indices: Sequence[int]) -> list[Image]:
        """The frames at `indices` (sorted, distinct), BGR uint8."""
        if self._video is None:
            return [self._check(read_image(self._images[k]), str(self._images[k])) for k in indices]
        wanted, out = set(indices), []
        cap = _open_video(self._video)
        try:
            for k in range(max(indices) + 1):
                if not cap.grab():
                    raise InputError(f"{self._video}: frame {k} cannot be decoded (the video ends early)")
                if k in wanted:
                    ok, frame = cap.retrieve()
                    if not ok:
                        raise InputError(f"{self._video}: frame {k} cannot be decoded")
                    out.append(self._check(_uint8(frame), f"{self._video} frame {k}"))
        finally:
            cap.release()
        return out

    def _check(self, img: Image, where: str) -> Image:
        shape = getattr(self, "shape", None)
        if shape is not None and img.shape[:2] != shape:
            raise InputError(
                f"{where}: {img.shape[1]}x{img.shape[0]} px, but the sequence's first frame is "
                f"{shape[1]}x{shape[0]} px"
            )
        return img


def open_sequence(inputs: Sequence[str]) -> FrameSequence:
    """The frame sequence that `inputs` name: image files, one folder, one glob pattern or one video."""
    if not inputs:
        raise InputError("no input: give image files, a folder of images or a video")
    if len(inputs) == 1:
        src = inputs[0]
        p = Path(src)
        if p.is_dir():
            files = sorted((f for f in p.iterdir() if f.suffix.lower() in IMAGE_EXTENSIONS), key=natural_key)
            if not files:
                raise InputError(f"{src}: no images ({', '.join(IMAGE_EXTENSIONS)}) in this folder")
            return FrameSequence(src, _checked_images(files))
        if not p.exists() and any(c in src for c in "*?["):
            files = sorted((Path(f) for f in glob.glob(src)), key=natural_key)
            if not files:
                raise InputError(f"{src}: no file matches this pattern")
            return FrameSequence(src, _checked_images(files))
        if p.suffix.lower() in VIDEO_EXTENSIONS:
            if not p.is_file():
                raise InputError(f"{src}: no such file")
            return FrameSequence(src, video=p)
    for s in inputs:
        if Path(s).is_dir() or Path(s).suffix.lower() in VIDEO_EXTENSIONS:
            raise InputError(f"{s}: give image files, or one folder, one pattern or one video alone")
    return FrameSequence(inputs[0], _checked_images([Path(s) for s in inputs]))


def _checked_images(files: Sequence[Path]) -> list[Path]:
    for f in files:
        if not f.is_file():
            raise InputError(f"{f}: no such file")
        if f.suffix.lower() not in IMAGE_EXTENSIONS:
            raise InputError(
                f"{f}: neither an image ({', '.join(IMAGE_EXTENSIONS)}) "
                f"nor a video ({', '.join(VIDEO_EXTENSIONS)})"
            )
        if not cv2.haveImageReader(str(f)):
            raise InputError(f"{f}: cannot be read as an image (not an image file, or damaged)")
    return list(files)


def read_image(path: Path) -> Image:
    """An image file as 8-bit BGR; `InputError` naming the file if it cannot be read as one."""
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)  # greyscale and 16-bit files come back as 8-bit BGR
    if img is None:
        raise InputError(f"{path}: cannot be read as an image (not an image file, or damaged)")
    return _uint8(img)


def _uint8(img: ArrayLike) -> Image:
    return np.asarray(img, dtype=np.uint8)


def _open_video(path: Path) -> cv2.VideoCapture:
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise InputError(f"{path}: cannot be opened as a video (not a video, or no decoder for it here)")
    return cap


def _count_video_frames(path: Path) -> int:
    """The frames a video really holds (its header's count can be wrong): one decoding pass."""
    cap = _open_video(path)
    n = 0
    try:
        while cap.grab():
            n += 1
    finally:
        cap.release()
    return n


def median_background(seq: FrameSequence, frames: int = MEDIAN_FRAMES) -> Image:
    """The per-pixel median of up to `frames` frames spread evenly over `seq` (at least 3)."""
    if len(seq) < 3:
        raise InputError(f"{seq.source}: a median background needs >= 3 frames, got {len(seq)}")
    idx = sorted({int(round(k)) for k in np.linspace(0, len(seq) - 1, min(frames, len(seq)))})
    stack = np.stack(seq.read(idx))
    out = np.empty(stack.shape[1:], dtype=np.uint8)
    for r in range(0, seq.shape[0], 64):  # by bands of rows: numpy's median works on a float64 copy
        out[r : r + 64] = np.median(stack[:, r : r + 64], axis=0) + 0.5  # +0.5: an even count's midpoint
    return out


def background_image(spec: str, seq: FrameSequence) -> Image | None:
    """The background `spec` names for `seq` ("median", "first", "none" or an image file); None: none."""
    if spec == "none":
        return None
    if spec == "median":
        return median_background(seq)
    if spec == "first":
        return seq.read([0])[0]
    path = Path(spec)
    if not path.is_file():
        raise InputError(f"--background {spec}: not one of {', '.join(BACKGROUNDS)} nor an image file")
    img = read_image(path)
    if img.shape[:2] != seq.shape:
        raise InputError(
            f"--background {spec}: {img.shape[1]}x{img.shape[0]} px, but the frames are "
            f"{seq.shape[1]}x{seq.shape[0]} px"
        )
    return img


class SceneBackground:
    """A detector's background that follows global lighting changes (module docstring).

    Args:
        image: the empty scene (BGR uint8).
        gain_tolerance: relative gain change that makes a new scaled background [-].
        grid_px: spacing of the grid the gain is measured on [px].
    """

    def __init__(self, image: Image, gain_tolerance: float = 0.03, grid_px: int = 8) -> None:
        self.image = image
        self.gain_tolerance = gain_tolerance
        self._grid_px = grid_px
        self._grid = image[::grid_px, ::grid_px].astype(np.float32)
        self._usable = (self._grid > 16) & (self._grid < 240)  # neither too dark to divide by nor saturated
        self.gain = np.ones(3)
        self.updates = 0  # backgrounds rescaled for a lighting change

    def frame_gain(self, frame: Image) -> NDArray[np.float64]:
        """The per-channel gain (B, G, R) of `frame` against the background [-]."""
        ratio = frame[:: self._grid_px, :: self._grid_px].astype(np.float32) / np.maximum(self._grid, 1.0)
        return np.array([
            float(np.median(ratio[..., c][self._usable[..., c]])) if self._usable[..., c].any() else 1.0
            for c in range(3)
        ])  # fmt: skip

    def start(self, detector: BallDetector) -> None:
        """Give `detector` the background as it is (gain 1)."""
        self.gain = np.ones(3)
        detector.set_background(self.image)

    def follow(self, detector: BallDetector, frame: Image) -> None:
        """Before `detector` sees `frame`: rescale its background if the lighting has changed."""
        gain = self.frame_gain(frame)
        if np.max(np.abs(gain / self.gain - 1.0)) <= self.gain_tolerance:
            return
        self.gain = gain
        self.updates += 1
        scaled = self.image.astype(np.float32) * gain.astype(np.float32)
        detector.set_background(np.asarray(np.clip(scaled + 0.5, 0, 255), dtype=np.uint8))
