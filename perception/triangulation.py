"""Stereo triangulation with a first-order covariance, and the rectified-stereo formula.

`triangulate` undistorts both pixels (`cv2.undistortPoints`), solves the
linear DLT (`cv2.triangulatePoints`, Hartley & Zisserman, *Multiple View
Geometry*, 2nd ed., sec. 12.2), then takes two Gauss-Newton steps on the
reprojection error. The covariance is the first-order propagation of an
isotropic pixel noise of standard deviation sigma [px] through the
least-squares estimate (H&Z sec. 5.2)::

    Sigma_X = sigma^2 (J^T J)^-1,   J = d(u1, v1, u2, v2) / dX  (4x3)

with, per camera, `d(u, v)/dX = [[fx, s], [0, fy]] [[1/z, 0, -x/z^2], [0, 1/z, -y/z^2]] R`
at the camera-frame point (x, y, z).
"""

from __future__ import annotations

from typing import NamedTuple

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from perception.camera import Camera
from ttbot.errors import InputError, PerceptionError

FloatArray = NDArray[np.float64]


class Triangulation(NamedTuple):
    """A triangulated point.

    Attributes:
        xyz: world point [m], shape (3,).
        cov: 3x3 covariance [m^2].
        reprojection_px: RMS reprojection error over the two views [px].
        depth_m: depth of the point in the first camera (its camera-frame z) [m].
    """

    xyz: FloatArray
    cov: FloatArray
    reprojection_px: float
    depth_m: float


def projection_jacobian(cam: Camera, xyz: FloatArray) -> FloatArray:
    """d(u, v)/dX [px/m], 2x3, of the undistorted pinhole projection of world point `xyz` [m]."""
    x, y, z = cam.R @ xyz + cam.t
    dn = np.array([[1 / z, 0, -x / z**2], [0, 1 / z, -y / z**2]])
    return cam.K[:2, :2] @ dn @ cam.R


def _pinhole(cam: Camera, xyz: FloatArray) -> FloatArray:
    x, y, z = cam.R @ xyz + cam.t
    return cam.K[:2, :2] @ np.array([x / z, y / z]) + cam.K[:2, 2]


def triangulate(
    cam_a: Camera,
    cam_b: Camera,
    uv_a: ArrayLike,
    uv_b: ArrayLike,
    sigma_px: float = 0.3,
    undistort: bool = True,
) -> Triangulation:
    """The world point seen at pixel `uv_a` [px] by `cam_a` and `uv_b` by `cam_b`.

    Args:
        cam_a: first camera.
        cam_b: second camera.
        uv_a: (u, v) [px] in `cam_a`'s (distorted) image.
        uv_b: (u, v) [px] in `cam_b`'s image.
        sigma_px: standard deviation of each pixel coordinate [px].
        undistort: whether the pixels are distorted image coordinates (True) or ideal pinhole ones.

    Raises:
        InputError: non-finite pixels or sigma.
        PerceptionError: the rays are parallel or the point lies behind a camera.
    """
    a = np.asarray(uv_a, dtype=np.float64).reshape(2)
    b = np.asarray(uv_b, dtype=np.float64).reshape(2)
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b)) and np.isfinite(sigma_px) and sigma_px > 0):
        raise InputError(
            f"triangulate({cam_a.name}, {cam_b.name}): pixels {a}, {b} and sigma {sigma_px} must be finite"
        )
    if undistort:
        a = cam_a.undistort(a)[0]
        b = cam_b.undistort(b)[0]
    X4 = cv2.triangulatePoints(cam_a.P, cam_b.P, a.reshape(2, 1), b.reshape(2, 1)).ravel()
    if abs(X4[3]) < 1e-12:
        raise PerceptionError(f"triangulate({cam_a.name}, {cam_b.name}): rays are parallel")
    X = X4[:3] / X4[3]
    obs = np.concatenate([a, b])
    for _ in range(2):
        za, zb = (cam_a.R @ X + cam_a.t)[2], (cam_b.R @ X + cam_b.t)[2]
        if za <= 0 or zb <= 0:
            raise PerceptionError(f"triangulate({cam_a.name}, {cam_b.name}): point lies behind a camera")
        J = np.vstack([projection_jacobian(cam_a, X), projection_jacobian(cam_b, X)])
        r = obs - np.concatenate([_pinhole(cam_a, X), _pinhole(cam_b, X)])
        X = X + np.linalg.lstsq(J, r, rcond=None)[0]
    J = np.vstack([projection_jacobian(cam_a, X), projection_jacobian(cam_b, X)])
    r = obs - np.concatenate([_pinhole(cam_a, X), _pinhole(cam_b, X)])
    JtJ = J.T @ J
    if np.linalg.cond(JtJ) > 1e12:
        raise PerceptionError(
            f"triangulate({cam_a.name}, {cam_b.name}): degenerate geometry (rays nearly parallel)"
        )
    cov = sigma_px**2 * np.linalg.inv(JtJ)
    cov = 0.5 * (cov + cov.T)
    depth = float((cam_a.R @ X + cam_a.t)[2])
    return Triangulation(X, cov, float(np.sqrt(np.mean(r**2))), depth)


def rectified_point(
    f_px: float, cx: float, cy: float, baseline_m: float, u_left: float, v_left: float, u_right: float
) -> FloatArray:
    """The point in the left camera's frame [m] from a rectified pair (the paper's stereo formula).

    For rectified cameras with focal length f [px], principal point (cx, cy)
    [px] and baseline b [m] along the left camera's x axis, the disparity
    d = u_left - u_right [px] gives::

        Z = f b / d,   X = (u_left - cx) Z / f,   Y = (v_left - cy) Z / f

    and, to first order, sigma_Z = Z^2 / (f b) sigma_d.
    """
    d = u_left - u_right
    if not d > 0:
        raise PerceptionError(f"rectified_point: disparity {d} px must be > 0")
    Z = f_px * baseline_m / d
    return np.array([(u_left - cx) * Z / f_px, (v_left - cy) * Z / f_px, Z])
