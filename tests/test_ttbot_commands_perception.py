"""Tests of `ttbot.commands.perception`: the calibrate command end to end, and its errors."""

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from perception.camera import Camera
from perception.rig import load_rig
from sim.boards import board_view
from ttbot.cli import main


def test_calibrate_writes_a_rig_and_prints_rms(tmp_path, capsys):
    """`ttbot calibrate` on synthetic board pairs prints RMS per camera and pair and writes a loadable rig."""
    K = np.array([[700.0, 0, 320], [0, 700, 240], [0, 0, 1]])
    left = Camera(name="left", width=640, height=480, K=K)
    right = Camera(name="right", width=640, height=480, K=K, t=np.array([-0.2, 0.0, 0.0]))
    rng = np.random.default_rng(0)
    for i in range(8):
        Rb = Rotation.from_euler("xyz", rng.uniform(-25, 25, 3), degrees=True).as_matrix()
        tb = np.array([0.1 + rng.uniform(-0.1, 0.1), rng.uniform(-0.05, 0.05), rng.uniform(1.0, 1.3)])
        tb -= Rb @ np.array([0.12, 0.08, 0.0])
        cv2.imwrite(str(tmp_path / f"left{i:02d}.png"), board_view(left, Rb, tb, 7, 5, 0.04))
        cv2.imwrite(str(tmp_path / f"right{i:02d}.png"), board_view(right, Rb, tb, 7, 5, 0.04))
    out = tmp_path / "rig.yaml"
    rc = main(
        ["calibrate", "--images", str(tmp_path), "--board", "7x5", "--square", "0.04", "--out", str(out)]
    )
    captured = capsys.readouterr()
    text = captured.out
    assert rc == 0 and "left: RMS" in text and "right: RMS" in text and "stereo pair: RMS" in text
    assert "warning" not in captured.err
    rig = load_rig(out, check_coverage=False)  # not yet registered to the table
    assert abs(np.linalg.norm(rig.camera("right").centre) - 0.2) < 0.002


def test_calibrate_warns_in_one_line_when_the_views_are_one_view(tmp_path, capsys):
    """Four copies of one board view calibrate, with one warning line on stderr, also in the rig file."""
    K = np.array([[700.0, 0, 320], [0, 700, 240], [0, 0, 1]])
    Rb = Rotation.from_euler("xyz", (10, -15, 5), degrees=True).as_matrix()
    tb = np.array([-0.05, -0.05, 1.1])
    for i in range(4):
        for name, t in (("left", np.zeros(3)), ("right", np.array([-0.2, 0.0, 0.0]))):
            cam = Camera(name=name, width=640, height=480, K=K, t=t)
            cv2.imwrite(str(tmp_path / f"{name}{i:02d}.png"), board_view(cam, Rb, tb, 7, 5, 0.04))
    out = tmp_path / "rig.yaml"
    args = ["calibrate", "--images", str(tmp_path), "--board", "7x5", "--square", "0.04", "--out", str(out)]
    assert main(args) == 0
    err = capsys.readouterr().err
    assert err.startswith("ttbot: warning: the board's orientation varies by 0.0 deg")
    assert err.count("\n") == 1
    assert "# Warning: the board's orientation" in out.read_text()


def test_calibrate_bad_input_is_a_one_line_error(tmp_path, capsys):
    """An empty folder exits 2 with a one-line message naming what is missing."""
    rc = main(
        ["calibrate", "--images", str(tmp_path), "--board", "7x5", "--square", "0.04", "--out", "x.yaml"]
    )
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("ttbot: error:") and "left" in err and err.count("\n") == 1


def test_calibrate_checks_square_and_out_before_it_calibrates(tmp_path, capsys):
    """An infinite --square, an --out in a missing folder or not a .yaml exits 2 in one line naming the
    option; the --out checks come before any image is read (the image folder here is empty)."""
    blank = np.zeros((48, 64, 3), np.uint8)
    images = tmp_path / "images"
    images.mkdir()
    for name in ("left01.png", "right01.png"):
        cv2.imwrite(str(images / name), blank)
    base = ["calibrate", "--board", "7x5"]
    cases = [
        (["--images", str(images), "--square", "inf", "--out", str(tmp_path / "rig.yaml")], "--square inf"),
        (["--images", str(tmp_path / "empty"), "--square", "0.04", "--out", str(tmp_path / "no/rig.yaml")],
         "there is no folder"),
        (["--images", str(tmp_path / "empty"), "--square", "0.04", "--out", str(tmp_path / "rig.txt")],
         ".yaml or .yml"),
    ]  # fmt: skip
    for args, what in cases:
        assert main(base + args) == 2
        err = capsys.readouterr().err
        assert err.startswith("ttbot: error:") and what in err and err.count("\n") == 1
    assert not (tmp_path / "rig.yaml").exists()


def test_eval_perception_prints_one_json_object(capsys):
    """`ttbot eval-perception --mode projected --json` flies launcher balls and prints every figure."""
    import json

    rc = main(["eval-perception", "--mode", "projected", "--n", "1", "--seed", "0", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out["mode"] == "projected" and out["frames"] > 0
    for key in (
        "rms_3d_error_mm",
        "median_3d_error_mm",
        "median_px_error",
        "detection_rate",
        "false_positive_rate",
    ):
        assert key in out
    assert set(out["fusion"]) == {"covariance", "depth"}


def test_bench_perception_prints_its_figures(capsys):
    """`ttbot bench perception` prints per-frame detection times and stereo pairs per second."""
    assert main(["bench", "perception", "--frames", "20"]) == 0
    text = capsys.readouterr().out
    assert "full frame" in text and "ROI" in text and "pairs/s" in text
