"""Tests of `sim.cameras` (with `sim.drawn` and `sim.rendered`): the three synthetic camera fidelities."""

import dataclasses

import mujoco
import numpy as np
import pytest

from perception.camera import Camera
from perception.detector import BallDetector, DetectorConfig
from perception.rig import Rig, load_rig
from sim.cameras import SyntheticCameraConfig, SyntheticCameras
from sim.drawn import Noise, add_noise
from ttbot.errors import ConfigError, InputError

RIG = load_rig()
X = np.array([-0.7, 0.15, 0.25])

TINY_MJCF = """<mujoco><visual><headlight ambient=".4 .4 .4" diffuse=".6 .6 .6"/></visual>
<worldbody><light pos="0 0 4" dir="0 0 -1" diffuse=".5 .5 .5"/>
<geom name="floor" type="plane" size="5 5 .1" pos="0 0 -0.76" rgba=".3 .3 .35 1"/>
<geom name="table" type="box" size="1.37 .7625 .015" pos="0 0 -0.015" rgba="0.1 0.2 0.45 1"/>
<body name="ball" pos="0 0 0.3"><freejoint/><geom type="sphere" size="0.02" mass="0.0027"/></body>
</worldbody></mujoco>"""


def test_projected_pixels_scatter_with_the_configured_noise():
    """`projected` pixels are the true projection plus noise of the configured sigma; drop-outs give None."""
    cfg = SyntheticCameraConfig(pixel_sigma_px=0.5, dropout_prob=0.1, outlier_prob=0.0)
    sc = SyntheticCameras(RIG, "projected", seed=0, config=cfg)
    truth = RIG.camera("left").project(X)[0]
    got = [sc.pixels(0.0, X)["left"] for _ in range(2000)]
    hits = np.array([g for g in got if g is not None])
    assert 0.07 < 1 - len(hits) / len(got) < 0.13
    np.testing.assert_allclose(hits.std(axis=0), 0.5, rtol=0.1)
    np.testing.assert_allclose(hits.mean(axis=0), truth, atol=0.05)
    assert sc.pixels(0.0, np.array([5.0, 0.0, 0.2]))["left"] is None  # out of the frame


def test_same_seed_same_frames():
    """Two `drawn` camera sets with the same seed give identical images."""
    a = SyntheticCameras(RIG, "drawn", seed=3).frames(0.0, X, np.zeros(3))
    b = SyntheticCameras(RIG, "drawn", seed=3).frames(0.0, X, np.zeros(3))
    assert all(np.array_equal(a[k], b[k]) for k in a)


def test_drawn_ball_has_its_projected_radius_and_centre():
    """In a `drawn` frame the detector finds the ball at its projection with about its projected radius."""
    sc = SyntheticCameras(RIG, "drawn", seed=1)
    frames = sc.frames(0.0, X, np.zeros(3))
    for cam in RIG.cameras:
        det = BallDetector(name=cam.name)
        det.set_background(sc.backgrounds()[cam.name])
        uv = cam.project(X)[0]
        # the ball is among the candidates (a drifting orange distractor may be too; the tracker sorts them)
        found = [d for d in det.detect(frames[cam.name]) if np.hypot(d.u - uv[0], d.v - uv[1]) < 0.3]
        assert found and found[0].radius_px == pytest.approx(cam.ball_radius_px(X, 0.02)[0], rel=0.2)


def test_drawn_frames_take_each_cameras_own_size():
    """A rig of a 640x480 and an 800x600 camera: each `drawn` frame has its camera's size, ball found."""
    left, right = RIG.cameras
    K = right.K.copy()
    K[0, 2], K[1, 2] = 399.5, 299.5
    rig = Rig(cameras=(left, dataclasses.replace(right, width=800, height=600, K=K)), pairs=RIG.pairs)
    sc = SyntheticCameras(rig, "drawn", seed=1)
    frames = sc.frames(0.0, X, np.zeros(3))
    for cam in rig.cameras:
        assert frames[cam.name].shape == (cam.height, cam.width, 3)
        det = BallDetector(name=cam.name)
        det.set_background(sc.backgrounds()[cam.name])
        uv = cam.project(X)[0]
        assert any(np.hypot(d.u - uv[0], d.v - uv[1]) < 0.3 for d in det.detect(frames[cam.name]))


def test_rendered_view_matches_the_camera_model():
    """MuJoCo renders through a rig camera with fx != fy and an off-centre principal point: the rendered
    ball's detected centre is its OpenCV projection within 0.3 px, also with lens distortion."""
    base = Camera.looking_at(name="a", position=(-0.7, 0.3, 2.0), target=(-0.5, 0.0, 0.2))
    K = np.array([[700.0, 0.0, 300.0], [0.0, 650.0, 250.0], [0.0, 0.0, 1.0]])
    cams = (
        Camera(name="a", width=640, height=480, K=K, R=base.R, t=base.t),
        Camera(
            name="b", width=640, height=480, K=K, dist=np.array([-0.15, 0.05, 0, 0, 0]), R=base.R, t=base.t
        ),
    )
    rig = Rig(cameras=cams, pairs=(("a", "b"),))
    sc = SyntheticCameras(
        rig, "rendered", 0, SyntheticCameraConfig(noise_sigma=0.0), mujoco.MjModel.from_xml_string(TINY_MJCF)
    )
    det = BallDetector(DetectorConfig(use_background=False))
    try:
        for pos in ([-0.5, 0.0, 0.2], [-0.9, 0.35, 0.1], [-0.2, -0.3, 0.3]):
            frames = sc.frames(0.0, np.array(pos), np.zeros(3))
            for cam in cams:
                uv = cam.project(np.array(pos))[0]
                found = det.detect(frames[cam.name])
                assert found and np.hypot(found[0].u - uv[0], found[0].v - uv[1]) < 0.3, (cam.name, pos)
    finally:
        sc.close()


def test_rendered_mode_uses_the_world_model_by_default():
    """Without a model, the rendered cameras render `sim.world.build_world()` and see the ball where it is."""
    sc = SyntheticCameras(RIG, "rendered", 0)
    try:
        frames = sc.frames(0.0, X, np.zeros(3))
        assert set(frames) == {"left", "right"} and frames["left"].shape == (480, 640, 3)
        found = BallDetector(DetectorConfig(use_background=False)).detect(frames["left"])
        uv = RIG.camera("left").project(X)[0]
        assert found and np.hypot(found[0].u - uv[0], found[0].v - uv[1]) < 0.5
    finally:
        sc.close()


def test_bad_modes_and_inputs_are_errors():
    """An unknown mode or a mode's wrong method is a ConfigError; a non-finite position an InputError."""
    with pytest.raises(ConfigError, match="mode"):
        SyntheticCameras(RIG, "painted")
    with pytest.raises(ConfigError, match="frames"):
        SyntheticCameras(RIG, "drawn").pixels(0.0, X)
    with pytest.raises(InputError, match="ball_pos"):
        SyntheticCameras(RIG, "projected").pixels(0.0, [np.nan, 0, 0])
    with pytest.raises(ConfigError, match="dropout_prob"):
        SyntheticCameraConfig(dropout_prob=2.0)


def test_rendered_frames_show_the_simulation_pose_without_touching_it():
    """Given the simulation's data, rendering copies its pose and never writes the simulation's state."""
    model = mujoco.MjModel.from_xml_string(TINY_MJCF)
    data = mujoco.MjData(model)
    data.qpos[:3] = (-0.3, 0.2, 0.5)
    before = data.qpos.copy()
    sc = SyntheticCameras(RIG, "rendered", 0, SyntheticCameraConfig(noise_sigma=0.0), model, data)
    try:
        frames = sc.frames(0.0, X, np.zeros(3))
    finally:
        sc.close()
    np.testing.assert_array_equal(data.qpos, before)
    found = BallDetector(DetectorConfig(use_background=False)).detect(frames["left"])
    uv = RIG.camera("left").project(X)[0]
    assert found and np.hypot(found[0].u - uv[0], found[0].v - uv[1]) < 0.3


def test_noise_is_added_with_saturation_as_in_integer_arithmetic():
    """The uint8 split of a noise image adds exactly clip(img + n, 0, 255), the dark and bright ends
    included, on a crop of a bank larger than the frame."""
    rng = np.random.default_rng(3)
    img = rng.integers(0, 256, size=(48, 64, 3)).astype(np.uint8)
    img[0, :5] = 0
    img[1, :5] = 255
    noise = np.round(rng.normal(0, 40, size=(60, 80, 3))).astype(np.int16)
    want = np.clip(img.astype(np.int16) + noise[:48, :64], 0, 255).astype(np.uint8)
    np.testing.assert_array_equal(add_noise(img, [Noise.of(noise)], rng), want)
