"""The detector and the tracker on recorded footage: `ttbot detect` and `ttbot track`.

Detection (`detect_frames`): one camera's frames in order through a `BallDetector`; from the second
frame on it searches a region of interest around where the last two detections say the ball is
(the last detection alone after one frame), and the full frame when that finds nothing or the ball
was not seen in the frame before.

Scoring against ground truth (`read_labels`, `score`): a labels file gives the true ball centre per
frame, JSON Lines `{"image": NAME_OR_INDEX, "u": px, "v": px}` (`"u": null`: no ball in the frame)
or CSV `image,u,v` (an empty u: no ball; a header line is skipped). The image is a frame's file name,
its path as given, or its index from 0 (a video's frames have only indices). A frame's best
detection is a hit when it lies within `hit_px(radius)` of the label: inside the detected ball, and
at least 3 px. The figures: the detection rate (hits over the frames with a ball), false-positive
frames (a best detection that is not a hit: in a frame without ball, or elsewhere than the ball),
and the median and 90th percentile of the best detection's pixel error over the frames with a ball
and a detection.

Tracking (`track_frames`, `split_flights`, `track_lines`): several cameras' synchronised sequences
through `Tracker.process`, each detector on its scene's median background; the observations split
into flights wherever more than `MAX_GAP_PERIODS` frame periods pass without one; each flight of at
least `MIN_FLIGHT_OBSERVATIONS` is one line of a tracks file (`prediction.track_eval`), its times
counted from its first observation (`t0`: that observation's time in the recording).
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from perception.detector import BallDetector, Detection
from perception.observation import BallObservation
from perception.rig import Rig
from perception.sequence import FrameSequence, Image, SceneBackground, median_background
from perception.tracker import Tracker
from ttbot.errors import InputError

MAX_GAP_PERIODS = 3  # a flight ends after more frame periods than this without an observation
MIN_FLIGHT_OBSERVATIONS = 10  # shorter flights are not written
Label = tuple[float, float] | None  # the true centre (u, v) [px], None: no ball in the frame


def hit_px(radius_px: float) -> float:
    """Largest distance [px] from the label at which a detection of this radius is the ball."""
    return max(3.0, radius_px) if math.isfinite(radius_px) else 3.0


@dataclass(frozen=True)
class FrameDetections:
    """The detections of one frame, best first."""

    index: int
    name: str
    detections: list[Detection]

    def text(self) -> str:
        """One line: the frame and each detection."""
        if not self.detections:
            return f"frame {self.index} {self.name}: no ball"
        return f"frame {self.index} {self.name}: " + "; ".join(
            f"u {d.u:.2f} v {d.v:.2f} r {d.radius_px:.2f} px elong {d.elongation:.2f} score {d.score:.3f}"
            + (" partial" if d.partial else "")
            for d in self.detections
        )

    def as_dict(self) -> dict[str, Any]:
        return {
            "frame": self.index,
            "file": self.name,
            "detections": [
                {
                    "u": round(d.u, 3),
                    "v": round(d.v, 3),
                    "radius_px": round(d.radius_px, 3),
                    "elongation": round(d.elongation, 3),
                    "score": round(d.score, 4),
                    "partial": d.partial,
                }
                for d in self.detections
            ],
        }


def detect_frames(
    seq: FrameSequence, detector: BallDetector, background: SceneBackground | None
) -> Iterator[tuple[FrameDetections, Image]]:
    """Each frame's detections (module docstring) with the frame itself."""
    if background is not None:
        background.start(detector)
    seen: list[tuple[int, Detection]] = []  # the last two frames with a detection
    for k, img in enumerate(seq):
        if background is not None:
            background.follow(detector, img)
        predicted = _predicted_pixel(seen, k)
        found = detector.detect(img, predicted)
        if not found and predicted is not None:
            found = detector.detect(img, None)
        if found:
            seen = [*seen[-1:], (k, found[0])]
        yield FrameDetections(k, seq.names[k], found), img


def _predicted_pixel(seen: list[tuple[int, Detection]], k: int) -> tuple[float, float] | None:
    if not seen or seen[-1][0] != k - 1:
        return None
    last = seen[-1][1]
    if len(seen) < 2 or seen[0][0] != k - 2:
        return last.u, last.v
    prev = seen[0][1]
    return 2 * last.u - prev.u, 2 * last.v - prev.v


def annotate(img: Image, found: FrameDetections, label: Label = None, labelled: bool = False) -> Image:
    """A copy of `img` with its detections drawn (a circle and a cross; the best green, others yellow)
    and, when `labelled`, the label's centre (a red cross) or "no ball"."""
    out = img.copy()
    scale = max(1, round(max(img.shape[:2]) / 640))
    for i, d in enumerate(found.detections):
        colour = (0, 255, 0) if i == 0 else (0, 220, 255)
        c = (int(round(d.u)), int(round(d.v)))
        r = max(3, int(round(d.radius_px * max(1.0, d.elongation)))) + 2 * scale
        cv2.circle(out, c, r, colour, scale, cv2.LINE_AA)
        cv2.drawMarker(out, c, colour, cv2.MARKER_CROSS, 2 * r, scale)
    if labelled and label is not None:
        lc = (int(round(label[0])), int(round(label[1])))
        cv2.drawMarker(out, lc, (0, 0, 255), cv2.MARKER_TILTED_CROSS, 8 * scale, scale)
    text = f"{found.index} {found.name}" + (" (labelled: no ball)" if labelled and label is None else "")
    cv2.putText(out, text, (4, 14 * scale), cv2.FONT_HERSHEY_SIMPLEX, 0.45 * scale, (255, 255, 255), scale)
    return out


def read_labels(path: str | Path, seq: FrameSequence) -> dict[int, Label]:
    """The labels of `seq`'s frames by frame index (module docstring); errors name `FILE:line N`."""
    p = Path(path)
    lines = _text_lines(p, "labels")
    by_name: dict[str, int] = {}
    for k, name in reversed(list(enumerate(seq.names))):  # a file name shared by frames: the first
        by_name[name] = k
    by_name.update({f: k for k, f in enumerate(seq.files)})
    labels: dict[int, Label] = {}
    rows = [(i, t) for i, t in enumerate(lines, start=1) if t.strip() and not t.lstrip().startswith("#")]
    for i, text in rows:
        where = f"{p}:line {i}"
        parsed = _label_line(text, where, header_ok=(i, text) == rows[0])
        if parsed is None:
            continue
        key, label = parsed
        k = _frame_index(key, by_name, len(seq), where)
        if k in labels:
            raise InputError(f"{where}: frame {k} ({seq.names[k]}) is labelled twice")
        labels[k] = label
    if not labels:
        raise InputError(f"{p}: the labels file holds no labels")
    return labels


def _text_lines(path: Path, what: str) -> list[str]:
    try:
        return path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        why = exc.strerror if isinstance(exc, OSError) else "not UTF-8 text"
        raise InputError(f"{path}: cannot read the {what} file ({why})") from exc


def _label_line(text: str, where: str, header_ok: bool) -> tuple[object, Label] | None:
    """(image, label) of one line, JSON or CSV; None for a CSV header line."""
    if text.lstrip().startswith("{"):
        try:
            obj = json.loads(text)
        except json.JSONDecodeError as exc:
            raise InputError(f"{where}: not valid JSON ({exc.msg} at column {exc.colno})") from exc
        missing = [k for k in ("image", "u") if k not in obj]
        if missing:
            raise InputError(f"{where}: missing key(s) {missing}")
        if obj["u"] is None:
            return obj["image"], None
        if "v" not in obj:
            raise InputError(f"{where}: missing key(s) ['v']")
        return obj["image"], (_pixel(obj["u"], "u", where), _pixel(obj["v"], "v", where))
    cells = [c.strip() for c in next(csv.reader([text]))]
    if len(cells) != 3 and not (len(cells) == 2 and cells[1] == ""):
        raise InputError(f"{where}: expected a JSON object or CSV `image,u,v`, got {text[:60]!r}")
    if header_ok and cells[1].lower() == "u":
        return None
    if cells[1] == "" or cells[1].lower() in ("null", "none"):
        return cells[0], None
    return cells[0], (_pixel(cells[1], "u", where), _pixel(cells[2], "v", where))


def _pixel(value: object, what: str, where: str) -> float:
    f = math.nan
    if isinstance(value, int | float | str) and not isinstance(value, bool):
        try:
            f = float(value)
        except ValueError:
            pass
    if not math.isfinite(f):
        raise InputError(f"{where}: {what} must be a finite number [px], got {value!r:.40}")
    return f


def _frame_index(key: object, by_name: Mapping[str, int], n: int, where: str) -> int:
    if isinstance(key, str) and key in by_name:
        return by_name[key]
    if isinstance(key, int) and not isinstance(key, bool) or isinstance(key, str) and key.isdigit():
        k = int(key)
        if 0 <= k < n:
            return k
        raise InputError(f"{where}: frame {k} is out of range: the sequence has {n} frames (0 to {n - 1})")
    raise InputError(f"{where}: no frame {key!r:.60} in the sequence (a file name or a frame index)")


def score(frames: Sequence[FrameDetections], labels: Mapping[int, Label]) -> dict[str, Any]:
    """Detection figures of the labelled frames (module docstring)."""
    with_ball = hits = false_frames = 0
    errors: list[float] = []
    for f in frames:
        if f.index not in labels:
            continue
        label, best = labels[f.index], (f.detections[0] if f.detections else None)
        if label is not None:
            with_ball += 1
        if best is None:
            continue
        if label is None:
            false_frames += 1
            continue
        err = math.hypot(best.u - label[0], best.v - label[1])
        errors.append(err)
        if err <= hit_px(best.radius_px):
            hits += 1
        else:
            false_frames += 1
    return {
        "labelled_frames": sum(f.index in labels for f in frames),
        "frames_with_ball": with_ball,
        "detection_rate": round(hits / with_ball, 4) if with_ball else None,
        "false_positive_frames": false_frames,
        "median_px_error": round(float(np.median(errors)), 3) if errors else None,
        "p90_px_error": round(float(np.percentile(errors, 90)), 3) if errors else None,
    }


def read_times(path: str | Path, frames: int) -> NDArray[np.float64]:
    """Frame times [s] from a text file, one a line (blank and `#` lines skipped), strictly increasing,
    one per frame."""
    p = Path(path)
    lines = _text_lines(p, "times")
    times: list[float] = []
    for i, text in enumerate(lines, start=1):
        if not text.strip() or text.lstrip().startswith("#"):
            continue
        try:
            t = float(text.strip().split(",")[0])
        except ValueError:
            t = math.nan
        if not math.isfinite(t):
            raise InputError(f"{p}:line {i}: a time [s] must be a finite number, got {text.strip()[:40]!r}")
        if times and t <= times[-1]:
            raise InputError(f"{p}:line {i}: times must increase: {t} s is not after {times[-1]} s")
        times.append(t)
    if len(times) != frames:
        raise InputError(f"{p}: {len(times)} times for {frames} frames; give one time per frame")
    return np.array(times)


def track_frames(
    rig: Rig, tracker: Tracker, sequences: Mapping[str, FrameSequence], times: NDArray[np.float64]
) -> Iterator[BallObservation | None]:
    """The tracker's observation (or None) at each synchronised frame, each detector on its sequence's
    median background; the sequences must have the same frame count and the rig's image sizes."""
    counts = {name: len(s) for name, s in sequences.items()}
    if len(set(counts.values())) != 1:
        raise InputError(f"the cameras' sequences differ in length: {counts} frames")
    for name, s in sequences.items():
        cam = rig.camera(name)
        if s.shape != (cam.height, cam.width):
            raise InputError(
                f"--camera {name}={s.source}: frames are {s.shape[1]}x{s.shape[0]} px, "
                f"but the rig's camera {name} is {cam.width}x{cam.height} px"
            )
    if not any(a in sequences and b in sequences for a, b in rig.pairs):
        raise InputError(f"give both cameras of at least one stereo pair of the rig: {list(rig.pairs)}")
    backgrounds = {name: SceneBackground(median_background(s)) for name, s in sequences.items()}
    for name, bg in backgrounds.items():
        bg.start(tracker.detectors[name])
    iters = {name: iter(s) for name, s in sequences.items()}
    for k, t in enumerate(times):
        frames: dict[str, NDArray[np.uint8] | None] = {}
        for name, it in iters.items():
            frames[name] = img = next(it)
            backgrounds[name].follow(tracker.detectors[name], img)
        yield tracker.process(float(t), k, frames)


def split_flights(
    observations: Sequence[BallObservation], period_s: float, max_gap_periods: int = MAX_GAP_PERIODS
) -> list[list[BallObservation]]:
    """The observations cut into flights wherever more than `max_gap_periods` frame periods
    (`period_s` [s]) pass without one."""
    flights: list[list[BallObservation]] = []
    for o in observations:
        if flights and o.t - flights[-1][-1].t <= (max_gap_periods + 1.5) * period_s:
            flights[-1].append(o)
        else:
            flights.append([o])
    return flights


def flight_summary(flight: Sequence[BallObservation]) -> dict[str, Any]:
    """A flight's observations, duration [s], first time [s], first and last frame, and whether it is
    long enough to keep."""
    return {
        "observations": len(flight),
        "duration_s": round(flight[-1].t - flight[0].t, 6),
        "t0": round(flight[0].t, 6),
        "frames": [flight[0].seq, flight[-1].seq],
        "kept": len(flight) >= MIN_FLIGHT_OBSERVATIONS,
    }


def track_line(flight: Sequence[BallObservation]) -> str:
    """One tracks-file line (`prediction.track_eval`): times from the flight's first observation."""
    t0 = flight[0].t
    return json.dumps({
        "t": [round(o.t - t0, 6) for o in flight],
        "pos": [[round(float(x), 6) for x in o.xyz] for o in flight],
        "t0": round(t0, 6),
    })  # fmt: skip
