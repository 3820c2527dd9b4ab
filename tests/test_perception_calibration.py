"""Tests of `perception.calibration` on synthetic checkerboard views made with the project's camera model."""

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from perception.calibration import (
    MIN_TILT_SPREAD_DEG,
    board_points,
    calibrate_folder,
    calibrate_pair,
    find_corners,
    pair_files,
    parse_board,
)
from perception.camera import Camera
from sim.boards import board_view
from ttbot.errors import InputError

COLS, ROWS, SQUARE = 9, 6, 0.04
BASELINE = 0.25  # [m]


def _pair() -> tuple[Camera, Camera]:
    K = np.array([[800.0, 0.0, 322.0], [0.0, 800.0, 238.0], [0.0, 0.0, 1.0]])
    left = Camera(name="left", width=640, height=480, K=K, dist=np.array([-0.12, 0.05, 0.001, -0.0005, 0.0]))
    R = Rotation.from_euler("y", 3, degrees=True).as_matrix()
    K_r = K.copy()
    K_r[0, 0], K_r[1, 1], K_r[0, 2] = 790.0, 792.0, 318.0
    right = Camera(
        name="right",
        width=640,
        height=480,
        K=K_r,
        dist=np.array([-0.1, 0.03, 0.0, 0.0, 0.0]),
        R=R,
        t=-R @ np.array([BASELINE, 0.0, 0.0]),
    )
    return left, right


def _views(n: int, seed: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
    left, right = _pair()
    rng = np.random.default_rng(seed)
    ls, rs = [], []
    for _ in range(n):
        Rb = Rotation.from_euler("xyz", rng.uniform(-35, 35, 3), degrees=True).as_matrix()
        centre = np.array([0.125 + rng.uniform(-0.2, 0.2), rng.uniform(-0.12, 0.12), rng.uniform(0.9, 1.4)])
        tb = centre - Rb @ np.array([(COLS - 1) * SQUARE / 2, (ROWS - 1) * SQUARE / 2, 0.0])
        ls.append(board_view(left, Rb, tb, COLS, ROWS, SQUARE))
        rs.append(board_view(right, Rb, tb, COLS, ROWS, SQUARE))
    return ls, rs


def test_synthetic_board_corners_land_where_the_camera_model_projects_them():
    """Detected corners of a rendered board agree with projectPoints of the board's corners within 0.1 px."""
    left, _ = _pair()
    Rb = Rotation.from_euler("xyz", (10, -15, 5), degrees=True).as_matrix()
    tb = np.array([-0.15, -0.1, 1.0])
    corners = find_corners(board_view(left, Rb, tb, COLS, ROWS, SQUARE), COLS, ROWS)
    assert corners is not None
    expected = left.project(board_points(COLS, ROWS, SQUARE).astype(np.float64) @ Rb.T + tb)
    assert np.abs(corners.reshape(-1, 2) - expected).max() < 0.1


def test_calibration_recovers_focal_length_principal_point_and_baseline():
    """From 20 synthetic view pairs: focal lengths within 0.5 %, principal points 2 px, baseline 1 mm."""
    ls, rs = _views(20, seed=0)
    res = calibrate_pair(ls, rs, COLS, ROWS, SQUARE)
    for cam, truth in zip(res.rig.cameras, _pair(), strict=True):
        np.testing.assert_allclose(np.diag(cam.K)[:2], np.diag(truth.K)[:2], rtol=0.005)
        np.testing.assert_allclose(cam.K[:2, 2], truth.K[:2, 2], atol=2.0)
    assert abs(res.baseline_m - BASELINE) < 0.001
    assert all(0 < v < 0.5 for v in res.rms_px.values())
    assert len(res.views) >= 10
    assert res.tilt_spread_deg > MIN_TILT_SPREAD_DEG and res.warning == ""


def test_twelve_copies_of_one_view_warn_that_they_do_not_constrain_the_calibration():
    """One view twelve times fits at a few hundredths of a pixel yet fixes no focal length or baseline
    (Zhang's degenerate configuration): the board's tilts spread over 0 deg, and the result warns."""
    ls, rs = _views(1, seed=0)
    res = calibrate_pair(ls * 12, rs * 12, COLS, ROWS, SQUARE)
    assert res.rms_px["stereo"] < 0.1
    assert res.tilt_spread_deg < 0.1
    assert "do not constrain the focal length and the baseline" in res.warning


def test_folder_calibration_reports_images_without_a_board(tmp_path):
    """A folder with too few usable pairs fails naming each image where no board was found."""
    ls, rs = _views(3, seed=1)
    blank = np.full_like(ls[0], 128)
    for i, (a, b) in enumerate(zip(ls, rs, strict=True)):
        cv2.imwrite(str(tmp_path / f"left{i:02d}.png"), a if i else blank)
        cv2.imwrite(str(tmp_path / f"right{i:02d}.png"), b)
    with pytest.raises(InputError, match=r"left00\.png: no 9x6 board found"):
        calibrate_folder(tmp_path, COLS, ROWS, SQUARE)


def test_unmatched_and_missing_images_are_named(tmp_path):
    """A left image without its right partner, or an empty folder, is an InputError that says so."""
    with pytest.raises(InputError, match="left"):
        pair_files(tmp_path)
    img = np.zeros((48, 64, 3), np.uint8)
    for name in ("left01.png", "right01.png", "left02.png"):
        cv2.imwrite(str(tmp_path / name), img)
    with pytest.raises(InputError, match="left02.png"):
        pair_files(tmp_path)
    with pytest.raises(InputError, match="not a directory"):
        pair_files(tmp_path / "nope")


@pytest.mark.parametrize("text", ["9", "9x", "axb", "1x6"])
def test_bad_board_specs_are_input_errors(text):
    """--board must be COLSxROWS with at least 2x2 inner corners."""
    with pytest.raises(InputError, match="board"):
        parse_board(text)
    assert parse_board("9x6") == (9, 6)
