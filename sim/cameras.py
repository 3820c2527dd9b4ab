"""Synthetic cameras from a rig file, in the three fidelities of DESIGN.md.

- `projected`: the true ball centre projected through each calibrated camera
  (`Camera.project`), plus Gaussian pixel noise, random drop-outs and
  outliers; no images (`pixels`).
- `drawn`: fast synthetic images (`sim.drawn`): the ball with its true
  projected radius and its motion blur over the exposure on a background
  with the table and clutter, sometimes a second orange object (`frames`).
- `rendered`: MuJoCo's offscreen renderer (`MUJOCO_GL=egl`) looking through
  each camera of the rig (`sim.rendered`), on the world's model (`frames`).

All three take the ball's centre [m] and velocity [m/s] at the trigger time
(mid-exposure) in the world frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from perception.rig import Rig
from sim.camera_modes import MODES
from sim.drawn import Distractor, Noise, add_noise, draw_background, draw_ball, random_distractor
from ttbot.config import check, check_range
from ttbot.errors import ConfigError, InputError

Image = NDArray[np.uint8]


@dataclass(frozen=True, kw_only=True)
class SyntheticCameraConfig:
    """Imperfections of the synthetic cameras.

    Attributes:
        pixel_sigma_px: `projected`: Gaussian noise of each pixel coordinate [px].
        dropout_prob: `projected`: probability that a camera misses the ball in a frame.
        outlier_prob: `projected`: probability of a detection anywhere in the image instead.
        noise_sigma: `drawn`/`rendered`: standard deviation of the sensor noise [grey levels].
        orange_clutter_prob: `drawn`: probability per scene of a still orange object in a view.
        distractor_prob: `drawn`: probability per scene of a drifting orange object in a view.
        blur_samples: `rendered`: renders averaged over the exposure (1: no motion blur).
    """

    pixel_sigma_px: float = 0.3
    dropout_prob: float = 0.02
    outlier_prob: float = 0.01
    noise_sigma: float = 2.0
    orange_clutter_prob: float = 0.3
    distractor_prob: float = 0.3
    blur_samples: int = 1

    def __post_init__(self) -> None:
        check_range(self, "pixel_sigma_px", 0.0, 100.0)
        for name in ("dropout_prob", "outlier_prob", "orange_clutter_prob", "distractor_prob"):
            check_range(self, name, 0.0, 1.0)
        check_range(self, "noise_sigma", 0.0, 50.0)
        check(
            isinstance(self.blur_samples, int) and 1 <= self.blur_samples <= 64,
            self,
            "blur_samples",
            "an integer in [1, 64]",
            self.blur_samples,
        )


class SyntheticCameras:
    """The rig's cameras looking at a simulated ball.

    Args:
        rig: the camera rig.
        mode: "projected", "drawn" or "rendered".
        seed: seed of every random draw (noise, clutter, drop-outs).
        config: the imperfections.
        model: `rendered` only: the MuJoCo model to render (with a free body "ball");
            `sim.world.build_world().model` when None.
        data: `rendered` only: the simulation's `MjData` whose pose (the arm's) the frames show;
            it is read, never written.
    """

    def __init__(
        self,
        rig: Rig,
        mode: str,
        seed: int = 0,
        config: SyntheticCameraConfig | None = None,
        model: Any = None,
        data: Any = None,
    ) -> None:
        if mode not in MODES:
            raise ConfigError(f"synthetic camera mode {mode!r}: must be one of {MODES}")
        self.rig, self.mode = rig, mode
        self.config = config or SyntheticCameraConfig()
        self.rng = np.random.default_rng(seed)
        self._backgrounds: dict[str, Image] = {}
        self._distractors: dict[str, Distractor] = {}
        self._noise: list[Noise] = []
        self._renderer = None
        if mode == "drawn":
            self.new_scene()
        elif mode == "rendered":
            from sim.rendered import RigRenderer

            self._renderer = RigRenderer(rig, model, data)

    def new_scene(self) -> None:
        """Draw new clutter (and distractors) for the `drawn` mode; the next trial looks different."""
        cfg = self.config
        self._backgrounds, self._distractors = {}, {}
        for cam in self.rig.cameras:
            self._backgrounds[cam.name] = draw_background(
                cam, self.rng, self.rng.random() < cfg.orange_clutter_prob
            )
            if self.rng.random() < cfg.distractor_prob:
                self._distractors[cam.name] = random_distractor(cam, self.rng)
        if cfg.noise_sigma > 0:  # one bank for all cameras, as large as the largest; each frame crops it
            shape = (max(c.height for c in self.rig.cameras), max(c.width for c in self.rig.cameras), 3)
            self._noise = [
                Noise.of(np.round(self.rng.normal(0, cfg.noise_sigma, size=shape)).astype(np.int16))
                for _ in range(4)
            ]

    def backgrounds(self) -> dict[str, Image]:
        """The `drawn` scene without ball or distractors, per camera (an empty-scene capture)."""
        return {k: v.copy() for k, v in self._backgrounds.items()}

    def truth(self, ball_pos: ArrayLike) -> dict[str, tuple[float, float] | None]:
        """The true ball-centre pixel (u, v) [px] per camera, None when the centre is out of the frame."""
        pos = _vec(ball_pos, "ball_pos")
        out: dict[str, tuple[float, float] | None] = {}
        for cam in self.rig.cameras:
            uv = cam.project(pos)
            out[cam.name] = (float(uv[0, 0]), float(uv[0, 1])) if cam.in_view(uv)[0] else None
        return out

    def pixels(
        self, t: float, ball_pos: ArrayLike, ball_vel: ArrayLike = (0, 0, 0)
    ) -> dict[str, tuple[float, float] | None]:
        """`projected` mode: the detected pixel per camera at trigger time t [s], None when missed."""
        if self.mode != "projected":
            raise ConfigError(f"pixels() is the projected mode's; this is {self.mode!r}: use frames()")
        cfg = self.config
        out: dict[str, tuple[float, float] | None] = {}
        for name, uv in self.truth(ball_pos).items():
            cam = self.rig.camera(name)
            r = self.rng.random()
            if uv is None or r < cfg.dropout_prob:
                out[name] = None
            elif r < cfg.dropout_prob + cfg.outlier_prob:
                out[name] = (float(self.rng.uniform(0, cam.width)), float(self.rng.uniform(0, cam.height)))
            else:
                n = self.rng.normal(0, cfg.pixel_sigma_px, size=2)
                out[name] = (uv[0] + float(n[0]), uv[1] + float(n[1]))
        return out

    def frames(self, t: float, ball_pos: ArrayLike, ball_vel: ArrayLike = (0, 0, 0)) -> dict[str, Image]:
        """`drawn`/`rendered` mode: one BGR image per camera at trigger time t [s]."""
        pos, vel = _vec(ball_pos, "ball_pos"), _vec(ball_vel, "ball_vel")
        if self.mode == "drawn":
            return {cam.name: self.drawn_frame(cam.name, t, pos, vel) for cam in self.rig.cameras}
        if self.mode == "rendered":
            assert self._renderer is not None
            imgs = self._renderer.render(pos, vel, self.rig.exposure_s, self.config.blur_samples)
            if self.config.noise_sigma > 0:
                for k, img in imgs.items():
                    n = self.rng.normal(0, self.config.noise_sigma, size=img.shape)
                    imgs[k] = np.clip(img + n, 0, 255).astype(np.uint8)
            return imgs
        raise ConfigError("frames() needs the drawn or rendered mode; the projected mode gives pixels()")

    def drawn_frame(
        self, camera: str, t: float, ball_pos: ArrayLike, ball_vel: ArrayLike = (0, 0, 0)
    ) -> Image:
        """`drawn` mode: camera `camera`'s BGR image at trigger time t [s] of a ball at `ball_pos` [m]
        moving at `ball_vel` [m/s] (its clutter, distractor, motion blur and noise)."""
        if self.mode != "drawn":
            raise ConfigError(f"drawn_frame() is the drawn mode's; this is {self.mode!r}")
        cam = self.rig.camera(camera)
        img = self._backgrounds[cam.name].copy()
        if cam.name in self._distractors:
            self._distractors[cam.name].draw(img, t)
        draw_ball(img, cam, _vec(ball_pos, "ball_pos"), _vec(ball_vel, "ball_vel"), self.rig.exposure_s)
        return add_noise(img, self._noise, self.rng) if self._noise else img

    def close(self) -> None:
        """Free the renderer (rendered mode)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def _vec(a: ArrayLike, name: str) -> NDArray[np.float64]:
    v = np.asarray(a, dtype=np.float64).reshape(-1)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise InputError(f"SyntheticCameras: {name} must be 3 finite numbers [m or m/s], got {a!r}")
    return v
