"""Tests of `perception.tracker`: frames or pixels in, fused observations out."""

import numpy as np
import pytest

from perception.placement import three_pairs_rig
from perception.rig import load_rig
from perception.tracker import Tracker, TrackerConfig
from sim.cameras import SyntheticCameras
from sim.drawn import Distractor
from ttbot.errors import ConfigError, InputError

RIG = load_rig()


def _pixels(rig, X):
    return {c.name: tuple(c.project(X)[0]) for c in rig.cameras}


def test_exact_pixels_give_the_point_and_its_cameras():
    """Noise-free pixels of both cameras give the ball's position, the trigger time, seq and camera names."""
    X = np.array([-0.8, 0.2, 0.3])
    obs = Tracker(RIG).process_pixels(1.25, 7, _pixels(RIG, X))
    assert obs is not None
    np.testing.assert_allclose(obs.xyz, X, atol=1e-6)
    assert (obs.t, obs.seq, obs.cameras) == (1.25, 7, ("left", "right"))
    assert np.all(np.linalg.eigvalsh(obs.cov) > 0)


def test_a_missing_frame_from_one_camera_gives_no_point():
    """With one camera of the only pair missing (None or absent), there is no 3D observation."""
    X = np.array([-0.8, 0.2, 0.3])
    px = _pixels(RIG, X)
    tracker = Tracker(RIG)
    assert tracker.process_pixels(0.0, 1, {"left": px["left"], "right": None}) is None
    assert tracker.process_pixels(0.0, 1, {"left": px["left"]}) is None
    sc = SyntheticCameras(RIG, "drawn", seed=0)
    frames = sc.frames(0.0, X, np.zeros(3))
    assert tracker.process(0.0, 2, {"left": frames["left"], "right": None}) is None


def test_an_outlier_pixel_is_not_matched():
    """A pixel far off the epipolar line of the other camera's pixel yields no point."""
    px = _pixels(RIG, np.array([-0.8, 0.2, 0.3]))
    px["right"] = (px["right"][0] + 40.0, px["right"][1] + 25.0)
    assert Tracker(RIG).process_pixels(0.0, 1, px) is None


def test_three_pairs_fuse_better_than_one_with_noise():
    """With noisy pixels, the three-pair rig's fused points err less than the top pair's alone."""
    rig3 = three_pairs_rig()
    sc = SyntheticCameras(rig3, "projected", seed=4)
    rng = np.random.default_rng(5)
    tracker = Tracker(rig3, TrackerConfig(max_reprojection_px=5.0))
    err3, err1 = [], []
    for k in range(200):
        X = rng.uniform([-1.2, -0.6, 0.05], [-0.1, 0.6, 0.4])
        px = sc.pixels(0.0, X)
        tracker.reset()
        obs = tracker.process_pixels(float(k), k, px)
        top = tracker.last.pair_points.get(("top_left", "top_right"))
        if obs is not None and top is not None and len(tracker.last.pair_points) == 3:
            err3.append(np.linalg.norm(obs.xyz - X))
            err1.append(np.linalg.norm(top.xyz - X))
    assert len(err3) > 100
    assert np.sqrt(np.mean(np.square(err3))) < 0.8 * np.sqrt(np.mean(np.square(err1)))


def test_drawn_frames_of_a_flight_are_tracked_to_millimetres():
    """A ball crossing the robot's half in drawn frames is observed in every frame within 4 mm."""
    sc = SyntheticCameras(RIG, "drawn", seed=2)
    tracker = Tracker(RIG)
    for name, bg in sc.backgrounds().items():
        tracker.detectors[name].set_background(bg)
    p0, v = np.array([-0.1, 0.3, 0.35]), np.array([-5.0, -1.5, -0.5])
    for k in range(40):
        t = k / RIG.trigger_hz
        X = p0 + v * t
        obs = tracker.process(t, k, sc.frames(t, X, v))
        assert obs is not None, f"frame {k}"
        assert np.linalg.norm(obs.xyz - X) < 0.004
    assert tracker.predicted_position(t + 0.005) is not None


def test_unknown_cameras_and_bad_config_are_errors():
    """A camera name not in the rig is an InputError; an unknown fusion rule a ConfigError."""
    with pytest.raises(InputError, match="unknown cameras"):
        Tracker(RIG).process_pixels(0.0, 0, {"middle": (1.0, 2.0)})
    with pytest.raises(ConfigError, match="fusion"):
        TrackerConfig(fusion="mean")


def test_a_still_object_that_matches_in_stereo_does_not_gate_out_the_ball():
    """An orange object seen alike by both cameras (a point 1.7 m over the table, still) makes a track
    that does not move like a ball: it is dropped after its second point, and its place refused, so
    that the ball, 2 m away, is tracked from the next frame on instead of being gated out by it."""
    tracker = Tracker(RIG)
    still = np.array([-0.55, 0.0, 1.69])
    dt = 0.005
    assert tracker.process_pixels(0.0, 1, _pixels(RIG, still)) is not None  # not known yet: a new track
    assert tracker.process_pixels(dt, 2, _pixels(RIG, still)) is None  # it did not move: not the ball
    for k in range(3, 8):
        ball = np.array([1.4 - 6.0 * k * dt, 0.05, 0.27])  # 6 m/s towards the robot
        obs = tracker.process_pixels(k * dt, k, _pixels(RIG, ball))
        assert obs is not None and np.linalg.norm(obs.xyz - ball) < 1e-6, k
    tracker.process_pixels(8 * dt, 8, {})
    assert tracker.process_pixels(0.2, 9, _pixels(RIG, still)) is None  # its place stays refused
    tracker.reset()
    assert tracker.process_pixels(0.3, 10, _pixels(RIG, still)) is not None  # until the next ball


def test_the_ball_merged_with_an_orange_object_in_one_view_is_not_placed_off_the_ball():
    """An orange object drawn against the ball in the left image makes one blob of the two, far longer
    than the ball's smear could be over the exposure: that frame gives no point (rather than one
    centimetres off at the blob's centre), and the next frame, the object gone, the ball again."""
    sc = SyntheticCameras(RIG, "drawn", seed=2)
    tracker = Tracker(RIG)
    for name, bg in sc.backgrounds().items():
        tracker.detectors[name].set_background(bg)
    p0, v = np.array([-0.1, 0.3, 0.35]), np.array([-5.0, -1.5, -0.5])
    left = RIG.camera("left")
    for k in range(12):
        t = k / RIG.trigger_hz
        X = p0 + v * t
        frames = sc.frames(t, X, v)
        if k == 10:
            u, w = left.project(X)[0]
            Distractor(centre=(u + 20.0, w), velocity=(0.0, 0.0), axes=(22.0, 9.0), angle_deg=0.0).draw(
                frames["left"], 0.0
            )
        obs = tracker.process(t, k, frames)
        if k == 10:
            assert obs is None, np.linalg.norm(obs.xyz - X)
        else:
            assert obs is not None and np.linalg.norm(obs.xyz - X) < 0.004, k
