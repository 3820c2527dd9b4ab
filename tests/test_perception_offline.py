"""Tests of `ttbot detect` and `ttbot track` (`perception.offline`, `perception.sequence`) on image files.

The footage is written to disk as a user's would be: PNG files (and an MJPG video) of the default
rig's two drawn cameras (`sim.drawn`: textured floor, table with white lines, clutter, a still orange
object in each view, sensor noise) watching known flights, the ball in view from the first frame.
The white-ball footage is painted here, since `sim.drawn` draws orange balls only.
"""

import json
import math

import cv2
import numpy as np
import pytest

from perception.detector import BallDetector, Detection, DetectorConfig, with_ball_colour
from perception.observation import BallObservation
from perception.offline import FrameDetections, read_labels, score, split_flights
from perception.rig import bundled_rig_path, load_rig
from perception.sequence import SceneBackground, median_background, open_sequence
from prediction.track_eval import read_tracks
from sim.cameras import SyntheticCameraConfig, SyntheticCameras
from sim.drawn import draw_background
from ttbot.cli import main

RIG = load_rig()
HZ = RIG.trigger_hz
G = np.array([0.0, 0.0, -9.81])
# (first frame, end frame, position [m], velocity [m/s]): a flight from frame 0, a short one, another
SEGMENTS = (
    (0, 30, (-0.1, 0.25, 0.30), (-4.0, -0.5, 1.0)),
    (38, 44, (-1.0, -0.3, 0.2), (2.0, 0.0, 0.0)),
    (52, 80, (-1.2, -0.2, 0.15), (3.5, 0.8, 2.0)),
)
FRAMES = 80


def _ball_at(k: int) -> tuple[np.ndarray, np.ndarray] | None:
    for a, b, p0, v0 in SEGMENTS:
        if a <= k < b:
            dt = (k - a) / HZ
            return np.array(p0) + np.array(v0) * dt + 0.5 * G * dt**2, np.array(v0) + G * dt
    return None


@pytest.fixture(scope="module")
def footage(tmp_path_factory):
    """left_NNNN.png in `rec`, right_NNNN.png in `rec/right`, left.avi (MJPG) if this OpenCV writes it;
    returns the folder, the true positions [m] and the true left pixels per frame (None: no ball)."""
    rec = tmp_path_factory.mktemp("rec")
    (rec / "right").mkdir()
    config = SyntheticCameraConfig(distractor_prob=0.0, orange_clutter_prob=1.0)
    cams = SyntheticCameras(RIG, "drawn", seed=3, config=config)
    video = cv2.VideoWriter(str(rec / "left.avi"), cv2.VideoWriter_fourcc(*"MJPG"), HZ, (640, 480))
    pos, uv = [], []
    for k in range(FRAMES):
        ball = _ball_at(k)
        behind_the_cameras = (np.array([0.0, 0.0, 10.0]), np.zeros(3))  # no ball in the frame
        p, v = ball if ball is not None else behind_the_cameras
        imgs = cams.frames(k / HZ, p, v)
        cv2.imwrite(str(rec / f"left_{k:04d}.png"), imgs["left"], [cv2.IMWRITE_PNG_COMPRESSION, 1])
        cv2.imwrite(
            str(rec / "right" / f"right_{k:04d}.png"), imgs["right"], [cv2.IMWRITE_PNG_COMPRESSION, 1]
        )
        video.write(imgs["left"])
        pos.append(None if ball is None else p)
        uv.append(None if ball is None else RIG.camera("left").project(p)[0])
    video.release()
    return rec, pos, uv


def _run(capsys, *args: str) -> tuple[int, str, str]:
    rc = main(list(args))
    out = capsys.readouterr()
    return rc, out.out, out.err


def _json_lines(text: str) -> list[dict]:
    return [json.loads(line) for line in text.splitlines()]


def _write_labels(path, uv, key=lambda k: f"left_{k:04d}.png") -> None:
    lines = [
        {"image": key(k), "u": None if p is None else float(p[0]), "v": None if p is None else float(p[1])}
        for k, p in enumerate(uv)
    ]
    path.write_text("".join(json.dumps(x) + "\n" for x in lines))


def test_detect_finds_the_ball_in_png_files_to_a_tenth_of_a_pixel(footage, capsys, tmp_path):
    """On the PNG files (a glob pattern) with the default median background: every frame with the ball
    (the first too) has it as its best detection, no frame without it has any, and the labels' summary
    agrees: 100 % detected, no false-positive frame, median error < 0.15 px, p90 < 0.3 px."""
    rec, _, uv = footage
    _write_labels(tmp_path / "labels.jsonl", uv)
    args = [
        str(rec / "left_*.png"),
        "--labels",
        str(tmp_path / "labels.jsonl"),
        "--annotate",
        str(tmp_path / "a"),
    ]
    rc, out, _ = _run(capsys, "detect", *args, "--json")
    rows = _json_lines(out)
    assert rc == 0 and len(rows) == FRAMES + 1
    errors = []
    for k, row in enumerate(rows[:-1]):
        assert row["frame"] == k and row["file"] == f"left_{k:04d}.png"
        if uv[k] is None:
            assert row["detections"] == [], k
        else:
            best = row["detections"][0]
            errors.append(math.hypot(best["u"] - uv[k][0], best["v"] - uv[k][1]))
    assert len(errors) == 64 and max(errors) < 1.0 and errors[0] < 0.5  # the ball in the first frame
    summary = rows[-1]["summary"]
    assert summary["frames"] == FRAMES and summary["frames_with_detection"] == 64
    assert summary["detection_rate"] == 1.0 and summary["false_positive_frames"] == 0
    assert summary["median_px_error"] < 0.15 and summary["p90_px_error"] < 0.3
    assert abs(summary["median_px_error"] - np.median(errors)) < 0.01
    drawn = sorted((tmp_path / "a").iterdir())
    assert [p.name for p in drawn[:2]] == ["000000_left_0000.png", "000001_left_0001.png"] and len(
        drawn
    ) == FRAMES
    first = cv2.imread(str(drawn[0]))
    u, v = (int(round(x)) for x in uv[0])
    ring = first[v - 12 : v + 13, u - 12 : u + 13]
    assert np.any(np.all(ring == (0, 255, 0), axis=-1))  # the best detection's green circle


def test_the_background_decides_what_is_a_ball(footage, capsys):
    """The still orange object in the view: colour alone (`none`, the default for one image) takes it for
    the best ball; the median background does not. The first frame as background (`first`) holds the
    ball of frame 0, so that frame is missed, where the median finds it; an image of the empty scene as
    the background finds the ball alone in a single frame."""
    rec, _, uv = footage
    rc, out, _ = _run(capsys, "detect", str(rec / "left_0000.png"), "--json")
    det = _json_lines(out)[0]["detections"]
    assert rc == 0 and len(det) == 2 and math.hypot(det[0]["u"] - uv[0][0], det[0]["v"] - uv[0][1]) > 50
    near = [d for d in det if math.hypot(d["u"] - uv[0][0], d["v"] - uv[0][1]) < 0.5]
    assert len(near) == 1  # the ball is the second
    empty = str(rec / "left_0030.png")  # a frame without the ball: the empty scene
    rc, out, _ = _run(capsys, "detect", str(rec / "left_0000.png"), "--background", empty, "--json")
    assert rc == 0 and [d["u"] for d in _json_lines(out)[0]["detections"]] == [d["u"] for d in near]
    for background, found in (("first", 0), ("median", 1)):
        rc, out, _ = _run(capsys, "detect", str(rec / "left_*.png"), "--background", background, "--json")
        assert rc == 0 and len(_json_lines(out)[0]["detections"]) == found, background


def test_detect_reads_a_video_with_csv_labels_by_frame_index(footage, capsys, tmp_path):
    """The same left frames as an MJPG video: every ball found, median error < 0.3 px (JPEG)."""
    rec, _, uv = footage
    video = rec / "left.avi"
    if video.stat().st_size < 1000:
        pytest.skip("this OpenCV cannot write MJPG videos")
    rows = ["image,u,v"] + [f"{k}," + ("," if p is None else f"{p[0]},{p[1]}") for k, p in enumerate(uv)]
    (tmp_path / "labels.csv").write_text("\n".join(rows) + "\n")
    rc, out, _ = _run(capsys, "detect", str(video), "--labels", str(tmp_path / "labels.csv"))
    last = out.splitlines()
    assert (
        rc == 0 and last[0].startswith("frame 0 left.avi: u ") and "frames: 80, with a detection: 64" in out
    )
    assert "64 with a ball; detection rate 100.0 %, false-positive frames 0" in last[-1]
    assert float(last[-1].split("median ")[1].split(" px")[0]) < 0.3


def _track_errors_mm(tracks_file, pos, t_offset: float = 0.0) -> list[list[float]]:
    errors = []
    for line in tracks_file.read_text().splitlines():
        row = json.loads(line)
        k0 = int(round((row["t0"] - t_offset) * HZ))
        assert row["t"][0] == 0.0 and np.allclose(np.diff(row["t"]), 1 / HZ)  # from its first observation
        errors.append(
            [1000 * float(np.linalg.norm(np.array(p) - pos[k0 + i])) for i, p in enumerate(row["pos"])]
        )
    return errors


def test_track_writes_each_flight_at_its_true_positions_and_times(footage, capsys, tmp_path):
    """Both cameras' PNG files (a glob and a folder) through `ttbot track`: three flights found, the short
    one (6 observations) dropped; the tracks file `prediction.track_eval` reads holds the two others, every
    frame of them, within 3 mm of the true centre (median < 1.5 mm), their times from their first frame."""
    rec, pos, _ = footage
    out_file = tmp_path / "tracks.jsonl"
    base = ["track", "--rig", str(bundled_rig_path()), "--camera", f"left={rec / 'left_*.png'}"]
    rc, out, _ = _run(
        capsys, *base, "--camera", f"right={rec / 'right'}", "--rate", "200", "--out", str(out_file)
    )
    lines = out.splitlines()
    assert rc == 0 and lines[0] == "flight 1: 30 observations, 0.145 s from 0.000 s (frames 0-29)"
    assert lines[1].endswith("(frames 38-43): too short, dropped") and "(frames 52-79)" in lines[2]
    assert "kept (>= 10 observations): 2" in lines[3]
    tracks = read_tracks(out_file)
    assert [len(t.t) for t in tracks] == [30, 28]
    errors = _track_errors_mm(out_file, pos)
    every = [e for flight in errors for e in flight]
    assert max(every) < 3.0 and float(np.median(every)) < 1.5
    # the same frames stamped by a times file (10 s into the recording): the same flights, shifted
    (tmp_path / "times.txt").write_text("# t [s]\n" + "".join(f"{10 + k / HZ:.6f}\n" for k in range(FRAMES)))
    times = ["--times", str(tmp_path / "times.txt")]
    rc, out, _ = _run(
        capsys, *base, "--camera", f"right={rec / 'right'}", *times, "--out", str(out_file), "--json"
    )
    flights = json.loads(out)["flights"]
    assert rc == 0 and [f["t0"] for f in flights] == [10.0, 10.19, 10.26]
    assert _track_errors_mm(out_file, pos, t_offset=10.0) == errors


def _white_footage(tmp_path, frames: int = 40):
    """A white ball flying over the table (white lines) past three still white balls, the light dimming
    from 100 to 75 % over the frames; returns the folder and the true centres [px]."""
    cam = RIG.camera("left")
    rng = np.random.default_rng(5)
    bg = draw_background(cam, rng)
    spare = [(120, 400), (520, 120), (200, 60)]  # still white balls on the floor and the table
    for u, v in spare:
        cv2.circle(bg, (u, v), 6, (235, 235, 235), -1, cv2.LINE_AA)
    folder = tmp_path / "white"
    folder.mkdir()
    truth = []
    for k in range(frames):
        p = np.array([-0.2 - 0.025 * k, 0.3 - 0.012 * k, 0.25 + 0.004 * k])
        uv, r = cam.project(p)[0], float(cam.ball_radius_px(p, 0.02)[0])
        mask = np.zeros(bg.shape[:2], np.uint8)
        cv2.circle(mask, (int(uv[0] * 16), int(uv[1] * 16)), int(r * 16), 255, -1, cv2.LINE_AA, 4)
        alpha = (mask / 255.0)[..., None]
        rows = np.clip((np.arange(bg.shape[0]) - (uv[1] - r)) / (2 * r), 0, 1)
        shade = (250 - 65 * rows)[:, None, None]  # lit from above: its lower half greyer
        img = bg * (1 - alpha) + shade * alpha
        img = img * (1.0 - 0.25 * k / (frames - 1)) + rng.normal(0, 2.0, img.shape)
        cv2.imwrite(str(folder / f"w{k}.png"), np.clip(img, 0, 255).astype(np.uint8))
        truth.append(uv)
    return folder, truth


def test_white_ball_is_found_under_dimming_light_and_lines_and_still_balls_are_not(capsys, tmp_path):
    """`--ball white` on the painted footage: each frame holds one detection, the flying ball (the
    table's lines and the still white balls are background, though the light dims by a quarter), within
    0.2 px of its centre in the median and 1 px where it crosses the white centre line."""
    folder, truth = _white_footage(tmp_path)
    rc, out, _ = _run(capsys, "detect", str(folder), "--ball", "white", "--json")
    rows = _json_lines(out)[:-1]
    assert rc == 0 and [r["file"] for r in rows[:3]] == ["w0.png", "w1.png", "w2.png"]  # natural order
    errors = []
    for row, uv in zip(rows, truth, strict=True):
        assert len(row["detections"]) == 1, row
        errors.append(math.hypot(row["detections"][0]["u"] - uv[0], row["detections"][0]["v"] - uv[1]))
    assert len(errors) == 40 and float(np.median(errors)) < 0.2 and max(errors) < 1.0


def test_following_the_light_is_what_rejects_the_still_white_balls(tmp_path):
    """On the same footage, `SceneBackground` measures the dimming to 1 %; searching each whole frame, a
    detector whose median background follows the light finds the flying ball alone, one whose background
    does not (a median of the lights) also takes the still balls for balls in the brightest and the
    dimmest frames."""
    folder, _ = _white_footage(tmp_path)
    seq = open_sequence([str(folder)])
    bg = SceneBackground(median_background(seq))
    last = seq.read([len(seq) - 1])[0]
    assert np.allclose(bg.frame_gain(last) / bg.frame_gain(seq.read([0])[0]), 0.75, atol=0.01)

    def candidates(follow: bool) -> list[int]:
        detector = BallDetector(with_ball_colour(DetectorConfig(), "white"))
        bg.start(detector)
        counts = []
        for img in seq:
            if follow:
                bg.follow(detector, img)
            counts.append(len(detector.detect(img)))
        return counts

    assert candidates(follow=True) == [1] * len(seq) and bg.updates >= 3
    fixed = candidates(follow=False)
    assert fixed[:4] == fixed[-4:] == [4] * 4  # the ball and the three still ones


def test_labels_scoring_counts_hits_misses_and_false_frames(tmp_path):
    """Labels by file name, path or index (JSON and CSV); a best detection off the ball is a false-positive
    frame and not a hit, a detection in a frame labelled without ball too; errors over the ball frames."""
    for k in range(4):
        cv2.imwrite(str(tmp_path / f"f{k}.png"), np.zeros((20, 30, 3), np.uint8))
    seq = open_sequence([str(tmp_path)])
    (tmp_path / "l.jsonl").write_text(
        '{"image": "f0.png", "u": 10, "v": 10}\n'
        f'{{"image": "{tmp_path / "f1.png"}", "u": 10, "v": 10}}\n'
        '# a comment\n{"image": 2, "u": null}\n'
    )
    (tmp_path / "l.csv").write_text("image,u,v\nf0.png,10,10\nf1.png,10,10\n2,,\n")
    d = Detection(11.0, 10.0, 5.0, 1.0, 0.9)
    far = Detection(20.0, 10.0, 5.0, 1.0, 0.9)
    frames = [FrameDetections(0, "f0.png", [d]), FrameDetections(1, "f1.png", [far, d]),
              FrameDetections(2, "f2.png", [d]), FrameDetections(3, "f3.png", [])]  # fmt: skip
    for name in ("l.jsonl", "l.csv"):
        labels = read_labels(tmp_path / name, seq)
        assert labels == {0: (10.0, 10.0), 1: (10.0, 10.0), 2: None}
        assert score(frames, labels) == {
            "labelled_frames": 3,
            "frames_with_ball": 2,
            "detection_rate": 0.5,
            "false_positive_frames": 2,
            "median_px_error": 5.5,
            "p90_px_error": 9.1,
        }


def test_flights_split_after_more_than_three_empty_frame_periods():
    """Three missing frames keep a flight; four cut it."""
    times = [0, 1, 2, 6, 7, 12, 13]  # frames: 3 missing, then 4 missing
    obs = [BallObservation(t / 200, t, np.zeros(3), np.eye(3), ("left", "right")) for t in times]
    assert [[o.seq for o in f] for f in split_flights(obs, 1 / 200)] == [[0, 1, 2, 6, 7], [12, 13]]


def _bad_inputs(tmp_path, rec):
    (tmp_path / "empty").mkdir()
    (tmp_path / "text.png").write_text("not an image")
    (tmp_path / "notes.txt").write_text("not an image either")
    (tmp_path / "broken.avi").write_text("not a video")
    two = tmp_path / "two"
    two.mkdir()
    for k in range(2):
        cv2.imwrite(str(two / f"{k}.png"), np.zeros((480, 640, 3), np.uint8))
    (tmp_path / "bad.jsonl").write_text('{"image": "left_0000.png", "u": 1, "v": 2}\n{"image": oops}\n')
    (tmp_path / "unknown.jsonl").write_text('{"image": "nope.png", "u": 1, "v": 2}\n')
    (tmp_path / "times.txt").write_text("0.0\n0.005\n")
    left = f"left={rec / 'left_*.png'}"
    track = ["track", "--rig", str(bundled_rig_path()), "--camera", left]
    return [
        (["detect", str(tmp_path / "text.png")], "text.png: cannot be read as an image"),
        (["detect", str(tmp_path / "empty")], "empty: no images"),
        (["detect", str(tmp_path / "missing.png")], "missing.png: no such file"),
        (["detect", str(tmp_path / "notes.txt")], "notes.txt: neither an image"),
        (["detect", str(tmp_path / "broken.avi")], "broken.avi: cannot be opened as a video"),
        (["detect", str(two), "--background", "median"], "a median background needs >= 3 frames, got 2"),
        (["detect", str(rec / "left_*.png"), "--labels", str(tmp_path / "bad.jsonl")],
         "bad.jsonl:line 2: not valid JSON"),
        (["detect", str(rec / "left_*.png"), "--labels", str(tmp_path / "unknown.jsonl")],
         "unknown.jsonl:line 1: no frame 'nope.png'"),
        ([*track, "--camera", f"right={two}", "--rate", "200"], "differ in length"),
        ([*track, "--camera", f"middle={two}", "--rate", "200"], "the rig has no camera 'middle'"),
        ([*track, "--camera", "right", "--rate", "200"], "expected NAME=INPUT"),
        ([*track, "--rate", "200"], "at least one stereo pair"),
        ([*track, "--camera", f"right={rec / 'right'}", "--times", str(tmp_path / "times.txt")],
         "times.txt: 2 times for 80 frames"),
        ([*track, "--camera", f"right={rec / 'right'}", "--rate", "0"], "--rate 0.0: must be"),
    ]  # fmt: skip


def test_bad_input_is_one_line_naming_it_and_exit_2(footage, capsys, tmp_path):
    """Each bad input: exit 2, one line on stderr starting `ttbot: error:` that names what is wrong."""
    for args, what in _bad_inputs(tmp_path, footage[0]):
        rc, _, err = _run(capsys, *args)
        assert rc == 2 and err.startswith("ttbot: error:") and err.count("\n") == 1, (args, err)
        assert what in err, (what, err)
