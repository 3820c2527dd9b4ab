"""Tests of `perception.rig` and `perception.placement`: rig files and the bundled rigs' coverage."""

import numpy as np
import pytest

from perception.placement import RIG_MAKERS, coverage, three_pairs_rig
from perception.rig import bundled_rig_path, load_rig, robot_half_grid, save_rig
from ttbot.errors import ConfigError

DEFAULT_TEXT = bundled_rig_path().read_bytes()


def test_bundled_rigs_load_and_match_their_definitions():
    """The bundled YAML files are the rigs `perception.placement` defines (written by it)."""
    for name, make in RIG_MAKERS.items():
        rig, loaded = make(), load_rig(bundled_rig_path(name))
        assert loaded.pairs == rig.pairs and loaded.trigger_hz == 200.0
        for a, b in zip(loaded.cameras, rig.cameras, strict=True):
            np.testing.assert_allclose(a.K, b.K)
            np.testing.assert_allclose(a.R, b.R, atol=1e-9)
            np.testing.assert_allclose(a.t, b.t, atol=1e-9)
    assert len(load_rig(bundled_rig_path("three_pairs")).pairs) == 3


def test_default_rig_sees_the_robot_half_at_five_pixels_or_more():
    """Both default cameras frame all of the robot's half (2-50 cm up) with the ball at >= 5 px radius."""
    rig = load_rig()
    assert len(rig.pairs) == 1 and all((c.width, c.height) == (640, 480) for c in rig.cameras)
    grid = robot_half_grid(14)
    for cam in rig.cameras:
        c = coverage(cam, grid)
        assert c.in_view == 1.0
        assert c.min_radius_px >= 5.0


def test_save_then_load_round_trips(tmp_path):
    """A rig written by save_rig reads back equal, with the documentation header."""
    rig = three_pairs_rig()
    path = tmp_path / "rig.yaml"
    save_rig(rig, path, "a note")
    text = path.read_text()
    assert text.startswith("# ttbot camera rig") and "# a note" in text
    back = load_rig(path)
    assert back.names == rig.names and back.pairs == rig.pairs
    for a, b in zip(back.cameras, rig.cameras, strict=True):
        np.testing.assert_allclose(a.R, b.R, atol=1e-9)


CAM = "cameras:\n- {name: a, width: 640, height: 480, K: [[600,0,320],[0,600,240],[0,0,1]]}\n"
UP = "cameras:\n" + "".join(  # two cameras 3 m above the table's centre looking at the ceiling
    f"- {{name: {n}, width: 640, height: 480, K: [[600,0,320],[0,600,240],[0,0,1]], t: [0, 0, -3]}}\n"
    for n in "ab"
)


@pytest.mark.parametrize(
    "text, what",
    [
        ("cameras: []\n", "cameras"),
        (
            CAM + "pairs: [[a, b]]\n",
            "b",
        ),
        ("cameras:\n- {name: a, width: 640, K: [[600,0,320],[0,600,240],[0,0,1]]}\n", "height"),
        (
            "cameras:\n- {name: a, width: 640, height: 480, K: [[600,0,320],[0,600,240],[0,0,1]]}\nfps: 3\n",
            "fps",
        ),
        (CAM + "trigger_hz: fast\n", "trigger_hz"),
        (UP, "no stereo pairs"),
        (UP + "pairs: [[a, b]]\n", "see 0 % of the robot's half"),
    ],
)
def test_bad_rig_files_name_the_file_and_the_problem(tmp_path, text, what):
    """Empty camera lists, unknown pair cameras, missing fields, unknown keys, a rate that is no number,
    no stereo pair and pairs that do not see the robot's half raise ConfigError."""
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=what) as exc:
        load_rig(path)
    assert "bad.yaml" in str(exc.value)


def test_a_rig_file_that_is_not_utf8_is_a_config_error(tmp_path):
    """A rig file of other bytes than UTF-8 text raises ConfigError naming it."""
    path = tmp_path / "latin1.yaml"
    path.write_bytes("# caméra gauche\n".encode("latin-1") + DEFAULT_TEXT)
    with pytest.raises(ConfigError, match="not a UTF-8 text file") as exc:
        load_rig(path)
    assert "latin1.yaml" in str(exc.value)


def test_an_unregistered_rig_loads_without_the_coverage_check(tmp_path):
    """A rig whose pairs see none of the robot's half (as `ttbot calibrate` writes it) loads with
    check_coverage=False; the bundled rigs' pairs see all of the half."""
    path = tmp_path / "up.yaml"
    path.write_text(UP + "pairs: [[a, b]]\n")
    assert load_rig(path, check_coverage=False).stereo_coverage(robot_half_grid()) == 0.0
    for name in RIG_MAKERS:
        assert load_rig(bundled_rig_path(name)).stereo_coverage(robot_half_grid()) == 1.0


def test_the_full_table_rig_sees_the_opponents_half_too():
    """`full_table`'s far pair, the default pair's mirror image, frames the opponent's half at >= 5 px as
    the near pair frames the robot's: a ball is seen from the opponent's racket on."""
    rig = load_rig(bundled_rig_path("full_table"))
    opponent = robot_half_grid(14) * np.array([-1.0, 1.0, 1.0])
    for name in ("far_left", "far_right"):
        c = coverage(rig.camera(name), opponent)
        assert c.in_view == 1.0 and c.min_radius_px >= 5.0
    assert rig.stereo_coverage(opponent) == 1.0
