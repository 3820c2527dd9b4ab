"""Fast synthetic camera images: a scene background and a motion-blurred ball drawn on it.

The background of each camera is drawn once per scene from the camera model:
a textured floor, the table (dark blue top, white lines, a net), and clutter
(boxes and discs of random colours; sometimes an orange object that is not
the ball: a still one somewhere off the table, or one drifting anywhere
across the view). The ball is drawn per
frame: its centre is projected at `n` instants spread over the exposure
(centred on the trigger time), each instant's disc drawn anti-aliased with
its true projected radius, and the average of those discs is the ball's
coverage (alpha) mask, so a fast ball becomes a smear. Sensor noise is
added to every frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import cv2
import numpy as np
from numpy.typing import NDArray

from perception.camera import Camera
from prediction.table import BALL_RADIUS_M, HALF_LENGTH_M, HALF_WIDTH_M, NET_HEIGHT_M, NET_LENGTH_M

Image = NDArray[np.uint8]
_SHIFT = 4  # fixed-point bits of cv2 drawing coordinates
_ORANGE_BGR = (20, 120, 250)


@dataclass(frozen=True)
class Distractor:
    """An orange object that is not the ball: an ellipse in one camera's image.

    Attributes:
        centre: centre (u, v) [px] at time 0.
        velocity: drift (du/dt, dv/dt) [px/s].
        axes: semi-axes [px].
        angle_deg: orientation [deg].
    """

    centre: tuple[float, float]
    velocity: tuple[float, float]
    axes: tuple[float, float]
    angle_deg: float

    def draw(self, img: Image, t: float) -> None:
        """Draw it at time t [s] into `img` (in place)."""
        c = (self.centre[0] + self.velocity[0] * t, self.centre[1] + self.velocity[1] * t)
        cv2.ellipse(
            img,
            (int(c[0] * 16), int(c[1] * 16)),
            (int(self.axes[0] * 16), int(self.axes[1] * 16)),
            self.angle_deg,
            0,
            360,
            _ORANGE_BGR,
            -1,
            cv2.LINE_AA,
            _SHIFT,
        )


def _poly(img: Image, cam: Camera, pts: NDArray[np.float64], colour: tuple[int, int, int]) -> None:
    uv = cam.project(pts)
    if np.all(np.isfinite(uv)):
        cv2.fillPoly(img, [np.round(uv * 16).astype(np.int32)], colour, cv2.LINE_AA, _SHIFT)


def _line(
    img: Image, cam: Camera, a: tuple[float, ...], b: tuple[float, ...], colour: tuple[int, int, int]
) -> None:
    uv = cam.project(np.array([a, b], dtype=np.float64))
    if np.all(np.isfinite(uv)):
        p, q = np.round(uv * 16).astype(np.int64)
        cv2.line(img, (int(p[0]), int(p[1])), (int(q[0]), int(q[1])), colour, 2, cv2.LINE_AA, _SHIFT)


def draw_background(cam: Camera, rng: np.random.Generator, orange_clutter: bool = False) -> Image:
    """The scene without the ball as `cam` sees it (BGR, HxWx3 uint8)."""
    h, w = cam.height, cam.width
    img = np.empty((h, w, 3), dtype=np.uint8)
    img[:] = (70, 80, 90)
    texture = rng.integers(-12, 13, size=(h // 8 + 1, w // 8 + 1, 1))
    big = cv2.resize(texture.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)
    img[:] = np.clip(img.astype(np.float32) + big[..., None], 0, 255).astype(np.uint8)
    for _ in range(int(rng.integers(4, 9))):
        colour = tuple(int(c) for c in rng.integers(30, 230, size=3))
        if colour[2] > 150 and colour[1] < 150 and colour[0] < 90:  # no accidental orange
            colour = (colour[2], colour[1], colour[0])
        x, y = int(rng.integers(0, w)), int(rng.integers(0, h))
        sx, sy = int(rng.integers(10, 90)), int(rng.integers(10, 90))
        if rng.random() < 0.5:
            cv2.rectangle(img, (x, y), (x + sx, y + sy), colour, -1)
        else:
            cv2.circle(img, (x, y), sx // 2, colour, -1, cv2.LINE_AA)
    L, W = HALF_LENGTH_M, HALF_WIDTH_M
    _poly(img, cam, np.array([[-L, -W, 0], [L, -W, 0], [L, W, 0], [-L, W, 0]]), (90, 40, 20))
    white = (235, 235, 235)
    for a, b in (
        ((-L, -W, 0), (L, -W, 0)),
        ((L, -W, 0), (L, W, 0)),
        ((L, W, 0), (-L, W, 0)),
        ((-L, W, 0), (-L, -W, 0)),
    ):
        _line(img, cam, a, b, white)
    _line(img, cam, (-L, 0, 0), (L, 0, 0), white)
    n = NET_LENGTH_M / 2
    _poly(
        img, cam, np.array([[0, -n, 0], [0, n, 0], [0, n, NET_HEIGHT_M], [0, -n, NET_HEIGHT_M]]), (40, 40, 40)
    )
    _line(img, cam, (0, -n, NET_HEIGHT_M), (0, n, NET_HEIGHT_M), white)
    if orange_clutter:
        # an orange thing in the room (on the floor, a wall), not lying on the table the ball flies over
        table = cam.project(np.array([[-L, -W, 0], [L, -W, 0], [L, W, 0], [-L, W, 0]])).astype(np.float32)
        for _ in range(50):
            d = random_distractor(cam, rng, still=True)
            if np.any(~np.isfinite(table)) or cv2.pointPolygonTest(table, d.centre, True) < -max(d.axes):
                d.draw(img, 0.0)
                break
    return img


def random_distractor(cam: Camera, rng: np.random.Generator, still: bool = False) -> Distractor:
    """An orange object a few times the ball's size somewhere in `cam`'s view."""
    r = float(rng.uniform(14, 30))
    return Distractor(
        centre=(float(rng.uniform(0, cam.width)), float(rng.uniform(0, cam.height))),
        velocity=(0.0, 0.0) if still else (float(rng.uniform(-60, 60)), float(rng.uniform(-60, 60))),
        axes=(r, float(r * rng.uniform(0.3, 1.0))),
        angle_deg=float(rng.uniform(0, 180)),
    )


def draw_ball(
    img: Image,
    cam: Camera,
    pos: NDArray[np.float64],
    vel: NDArray[np.float64],
    exposure_s: float,
    samples: int = 0,
) -> bool:
    """Draw the ball (centre `pos` [m], velocity `vel` [m/s] at mid-exposure) into `img` in place.

    Args:
        img: the frame to draw into.
        cam: the camera.
        pos: ball centre at the trigger (mid-exposure) time [m].
        vel: ball velocity [m/s].
        exposure_s: shutter time [s].
        samples: instants over the exposure (0: enough for a smear step of at most half a pixel).

    Returns:
        Whether any of the ball fell in the frame.
    """
    ends = np.array([pos - vel * exposure_s / 2, pos + vel * exposure_s / 2])
    uv_ends = cam.project(ends)
    if not np.all(np.isfinite(uv_ends)):
        return False
    r_px = float(np.nanmax(cam.ball_radius_px(ends, BALL_RADIUS_M)))
    smear = float(np.linalg.norm(uv_ends[1] - uv_ends[0]))
    n = samples or min(32, max(1, math.ceil(smear / 0.5) + 1))
    s = np.linspace(-0.5, 0.5, n) if n > 1 else np.zeros(1)
    pts = pos[None, :] + s[:, None] * vel[None, :] * exposure_s
    uv = cam.project(pts)
    radii = cam.ball_radius_px(pts, BALL_RADIUS_M)
    pad = int(math.ceil(r_px)) + 3
    x0, y0 = int(math.floor(np.nanmin(uv[:, 0]))) - pad, int(math.floor(np.nanmin(uv[:, 1]))) - pad
    x1, y1 = int(math.ceil(np.nanmax(uv[:, 0]))) + pad, int(math.ceil(np.nanmax(uv[:, 1]))) + pad
    h, w = img.shape[:2]
    cx0, cy0, cx1, cy1 = max(0, x0), max(0, y0), min(w, x1), min(h, y1)
    if cx0 >= cx1 or cy0 >= cy1:
        return False
    acc = np.zeros((y1 - y0, x1 - x0), dtype=np.float32)
    disc = np.zeros_like(acc, dtype=np.uint8)
    for (u, v), r in zip(uv, radii, strict=True):
        disc[:] = 0
        centre = (int(round((u - x0) * 16)), int(round((v - y0) * 16)))
        cv2.circle(disc, centre, int(round(r * 16)), 255, -1, cv2.LINE_AA, _SHIFT)
        acc += disc
    alpha = (acc / (255.0 * n))[cy0 - y0 : cy1 - y0, cx0 - x0 : cx1 - x0, None]
    patch = img[cy0:cy1, cx0:cx1].astype(np.float32)
    # a little shading: lighter toward the image top, as if lit from above
    yy = np.linspace(-1, 1, cy1 - cy0, dtype=np.float32)[:, None, None]
    colour = np.array(_ORANGE_BGR, dtype=np.float32) * (1.0 - 0.08 * yy)
    img[cy0:cy1, cx0:cx1] = np.clip(patch * (1 - alpha) + colour * alpha, 0, 255).astype(np.uint8)
    return True


class Noise(NamedTuple):
    """A zero-mean noise image n split into its positive and negative parts, uint8 (up - down = n),
    so that adding it saturates in OpenCV's uint8 arithmetic (a tenth of numpy's int16 round trip)."""

    up: Image
    down: Image

    @staticmethod
    def of(noise: NDArray[np.int16]) -> Noise:
        return Noise(np.clip(noise, 0, 255).astype(np.uint8), np.clip(-noise, 0, 255).astype(np.uint8))


def add_noise(img: Image, noise_bank: list[Noise], rng: np.random.Generator) -> Image:
    """`img` plus (the top-left crop of) one of the precomputed zero-mean noise images, clipped to
    0-255 (a new array): clip(img + n) = (img + up) - down, each step saturating, since at each pixel
    one of up and down is 0."""
    h, w = img.shape[:2]
    noise = noise_bank[int(rng.integers(len(noise_bank)))]
    return np.asarray(cv2.subtract(cv2.add(img, noise.up[:h, :w]), noise.down[:h, :w]), dtype=np.uint8)
