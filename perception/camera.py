"""`Camera`: a calibrated pinhole camera in OpenCV's conventions.

Conventions (those of OpenCV's `calib3d`):

- Camera frame: origin at the optical centre, +z along the optical axis (into
  the scene), +x to the right of the image, +y down the image.
- Pixel coordinates (u, v): u along the image columns, v along the rows, the
  centre of the top-left pixel at (0, 0).
- Intrinsics `K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]` [px] and the
  distortion coefficients `dist = (k1, k2, p1, p2[, k3[, k4, k5, k6]])` of
  OpenCV's radial-tangential model.
- Pose: `camera_from_world`, the rigid transform taking a world point to the
  camera frame, `X_cam = R @ X_world + t` (`R` is OpenCV's `rvec` as a
  matrix, `t` its `tvec` [m]).

Projection uses `cv2.projectPoints`; undistortion `cv2.undistortPoints`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ttbot.arrays import checked_frozen_array
from ttbot.errors import ConfigError, InputError

FloatArray = NDArray[np.float64]


def _ro(a: ArrayLike, shape: tuple[int, ...], name: str) -> FloatArray:
    def error(_: FloatArray) -> ConfigError:
        return ConfigError(f"Camera.{name} = {a!r}: must be {shape} finite numbers")

    return checked_frozen_array(a, shape, error, reshape=True)


@dataclass(frozen=True, kw_only=True)
class Camera:
    """A calibrated camera.

    Attributes:
        name: the camera's name in its rig.
        width: image width [px].
        height: image height [px].
        K: 3x3 intrinsic matrix [px].
        dist: distortion coefficients (OpenCV order), 0, 4, 5 or 8 of them.
        R: 3x3 rotation of `camera_from_world`.
        t: translation of `camera_from_world` [m], shape (3,).
    """

    name: str
    width: int
    height: int
    K: FloatArray
    dist: FloatArray = field(default_factory=lambda: np.zeros(5))
    R: FloatArray = field(default_factory=lambda: np.eye(3))
    t: FloatArray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        if not (isinstance(self.name, str) and self.name):
            raise ConfigError(f"Camera.name = {self.name!r}: must be a non-empty string")
        for dim in ("width", "height"):
            v = getattr(self, dim)
            if not (isinstance(v, int) and 0 < v <= 100_000):
                raise ConfigError(f"Camera {self.name}.{dim} = {v!r}: must be a positive integer [px]")
        K = _ro(self.K, (3, 3), "K")
        if K[0, 0] <= 0 or K[1, 1] <= 0 or K[2, 2] != 1 or K[1, 0] or K[2, 0] or K[2, 1]:
            raise ConfigError(
                f"Camera {self.name}.K: must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]], fx, fy > 0"
            )
        dist = np.array(self.dist, dtype=np.float64).ravel()
        if dist.size not in (0, 4, 5, 8) or not np.all(np.isfinite(dist)):
            raise ConfigError(
                f"Camera {self.name}.dist: must be 0, 4, 5 or 8 finite coefficients, got {dist}"
            )
        dist = np.concatenate([dist, np.zeros(max(0, 5 - dist.size))])
        dist.setflags(write=False)
        R = _ro(self.R, (3, 3), "R")
        if not (np.allclose(R @ R.T, np.eye(3), atol=1e-6) and np.linalg.det(R) > 0):
            raise ConfigError(f"Camera {self.name}.R: must be a rotation matrix (orthonormal, det +1)")
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "dist", dist)
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "t", _ro(self.t, (3,), "t"))

    @classmethod
    def looking_at(
        cls,
        *,
        name: str,
        position: ArrayLike,
        target: ArrayLike,
        width: int = 640,
        height: int = 480,
        focal_px: float = 700.0,
        up: ArrayLike = (0.0, 0.0, 1.0),
    ) -> Camera:
        """A distortion-free camera at `position` [m] whose optical axis passes through `target` [m].

        The image's "up" (-y) is the projection of `up` (world z by default);
        the principal point is the image centre.
        """
        c = np.asarray(position, dtype=np.float64).reshape(3)
        z = np.asarray(target, dtype=np.float64).reshape(3) - c
        z /= np.linalg.norm(z)
        x = np.cross(z, np.asarray(up, dtype=np.float64))
        if np.linalg.norm(x) < 1e-9:
            raise ConfigError(f"Camera {name}: `up` is parallel to the optical axis")
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        R = np.stack([x, y, z])
        K = np.array([[focal_px, 0, (width - 1) / 2], [0, focal_px, (height - 1) / 2], [0, 0, 1.0]])
        return cls(name=name, width=width, height=height, K=K, dist=np.zeros(5), R=R, t=-R @ c)

    @property
    def centre(self) -> FloatArray:
        """The optical centre in the world frame [m]."""
        return -self.R.T @ self.t

    @property
    def P(self) -> FloatArray:
        """The 3x4 projection matrix `K [R | t]` of the undistorted image [px]."""
        return self.K @ np.hstack([self.R, self.t[:, None]])

    def to_camera(self, points: ArrayLike) -> FloatArray:
        """World points (N, 3) [m] in this camera's frame (N, 3) [m]."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        return p @ self.R.T + self.t

    def project(self, points: ArrayLike) -> FloatArray:
        """Pixel coordinates (N, 2) [px] of world points (N, 3) [m], distortion applied (cv2.projectPoints).

        Points behind the camera project to NaN (the caller checks with `in_view`).
        """
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        rvec, _ = cv2.Rodrigues(self.R)
        uv, _ = cv2.projectPoints(p, rvec, self.t, self.K, self.dist)
        out = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        out[self.to_camera(p)[:, 2] <= 1e-6] = np.nan
        return out

    def undistort(self, uv: ArrayLike) -> FloatArray:
        """Distorted pixels (N, 2) [px] to ideal pinhole pixels (N, 2) [px], same K (cv2.undistortPoints)."""
        pts = np.asarray(uv, dtype=np.float64).reshape(-1, 1, 2)
        if not np.all(np.isfinite(pts)):
            raise InputError(
                f"camera {self.name}: pixel coordinates must be finite, got {pts.reshape(-1, 2)}"
            )
        if not np.any(self.dist):
            return pts.reshape(-1, 2).copy()
        return np.asarray(cv2.undistortPoints(pts, self.K, self.dist, P=self.K), np.float64).reshape(-1, 2)

    def in_view(self, uv: ArrayLike, margin_px: float = 0.0) -> NDArray[np.bool_]:
        """Whether each pixel (N, 2) [px] lies inside the image, `margin_px` [px] from its border."""
        q = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        with np.errstate(invalid="ignore"):
            return (
                (q[:, 0] >= -0.5 + margin_px)
                & (q[:, 0] <= self.width - 0.5 - margin_px)
                & (q[:, 1] >= -0.5 + margin_px)
                & (q[:, 1] <= self.height - 0.5 - margin_px)
            )

    def ball_radius_px(self, points: ArrayLike, radius_m: float) -> FloatArray:
        """Apparent radius [px] of a sphere of radius `radius_m` [m] centred at world points (N, 3).

        The pinhole approximation `r = f R / Z` with `f = sqrt(fx fy)` and `Z` the depth [m].
        """
        z = self.to_camera(points)[:, 2]
        with np.errstate(divide="ignore"):
            return np.where(z > 0, np.sqrt(self.K[0, 0] * self.K[1, 1]) * radius_m / z, np.nan)
