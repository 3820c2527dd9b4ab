"""`Rig`: the cameras, their stereo pairs and their trigger, read from and written to one YAML file.

A rig file (see `perception/rigs/default.yaml` for a documented example)::

    trigger_hz: 200.0        # all cameras are triggered together [Hz]
    exposure_s: 0.001        # shutter time [s], centred on the trigger time
    cameras:
      - name: left
        width: 640           # [px]
        height: 480          # [px]
        K: [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]   # [px]
        dist: [k1, k2, p1, p2, k3]                 # OpenCV order
        R: [[...], [...], [...]]                   # camera_from_world rotation
        t: [tx, ty, tz]                            # camera_from_world translation [m]
    pairs:
      - [left, right]        # stereo pairs by camera name

Every camera is in the world frame of DESIGN.md (origin at the centre of the
table's surface, x toward the opponent, z up). A calibration gives poses
relative to the first camera of a pair; `ttbot calibrate` writes such a rig
with the left camera at the world origin, to be registered to the table
afterwards (or used as is for relative measurements).

A rig that plays must see where the robot plays the ball: `load_rig` refuses
a rig whose stereo pairs together see less than `MIN_ROBOT_HALF_SEEN` of the
robot's half (the points of `robot_half_grid`; seen: both cameras of a pair
have the ball's centre in their frame).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import ArrayLike, NDArray

from perception.camera import Camera
from ttbot.config import read_mapping
from ttbot.errors import ConfigError

RIGS_DIR = Path(__file__).parent / "rigs"
MIN_ROBOT_HALF_SEEN = 0.5  # [-]: below it most incoming balls cross the half unseen and are missed


def robot_half_grid(n: int = 12) -> NDArray[np.float64]:
    """Ball centres [m] (N, 3) on a grid over the robot's half, 2 cm to 50 cm above the surface."""
    xs = np.linspace(-1.37, 0.0, n)
    ys = np.linspace(-0.80, 0.80, n)
    zs = np.linspace(0.02, 0.50, max(2, n // 2))
    return np.array(list(itertools.product(xs, ys, zs)))


_HEADER = """\
# ttbot camera rig: cameras in OpenCV conventions, world frame of the table
# (origin at the centre of the playing surface, x toward the opponent, z up).
#   trigger_hz  all cameras are triggered together at this rate [Hz]
#   exposure_s  shutter time [s]; frames are stamped with the mid-exposure time
#   cameras     name, width/height [px], K (3x3 intrinsics [px]), dist (OpenCV
#               k1 k2 p1 p2 k3), R and t: camera_from_world (X_cam = R X_world + t [m])
#   pairs       stereo pairs [first, second] by camera name
"""


@dataclass(frozen=True, kw_only=True)
class Rig:
    """A set of synchronised cameras and the stereo pairs among them.

    Attributes:
        cameras: the cameras, names unique.
        pairs: stereo pairs as (first, second) camera names.
        trigger_hz: common trigger rate [Hz].
        exposure_s: shutter time [s], centred on the trigger time.
    """

    cameras: tuple[Camera, ...]
    pairs: tuple[tuple[str, str], ...]
    trigger_hz: float = 200.0
    exposure_s: float = 0.001

    def __post_init__(self) -> None:
        object.__setattr__(self, "cameras", tuple(self.cameras))
        object.__setattr__(self, "pairs", tuple((str(a), str(b)) for a, b in self.pairs))
        names = [c.name for c in self.cameras]
        if not names or len(set(names)) != len(names):
            raise ConfigError(f"Rig.cameras: need at least one camera and unique names, got {names}")
        for a, b in self.pairs:
            if a not in names or b not in names or a == b:
                raise ConfigError(f"Rig.pairs: [{a}, {b}] must name two different cameras of {names}")
        if not (np.isfinite(self.trigger_hz) and 0 < self.trigger_hz <= 10_000):
            raise ConfigError(f"Rig.trigger_hz = {self.trigger_hz!r}: must be in (0, 10000] [Hz]")
        if not (np.isfinite(self.exposure_s) and 0 <= self.exposure_s < 1 / self.trigger_hz):
            raise ConfigError(f"Rig.exposure_s = {self.exposure_s!r}: must be in [0, 1/trigger_hz) [s]")

    def camera(self, name: str) -> Camera:
        """The camera called `name`."""
        for c in self.cameras:
            if c.name == name:
                return c
        raise ConfigError(f"rig has no camera {name!r}; it has {[c.name for c in self.cameras]}")

    @property
    def names(self) -> tuple[str, ...]:
        """Camera names in rig order."""
        return tuple(c.name for c in self.cameras)

    def stereo_coverage(self, points: ArrayLike) -> float:
        """Share of the world points [m] (N, 3) that both cameras of at least one pair have in their frame."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        seen = {c.name: c.in_view(c.project(p)) for c in self.cameras}
        both = [seen[a] & seen[b] for a, b in self.pairs]
        return float(np.logical_or.reduce(both).mean()) if both else 0.0


def bundled_rig_path(name: str = "default") -> Path:
    """Path of a bundled rig file (`default`, `three_pairs`)."""
    path = RIGS_DIR / f"{name}.yaml"
    if not path.is_file():
        known = sorted(p.stem for p in RIGS_DIR.glob("*.yaml"))
        raise ConfigError(f"no bundled rig {name!r}; bundled: {known}")
    return path


def load_rig(path: str | Path | None = None, *, check_coverage: bool = True) -> Rig:
    """Read a rig YAML file (the bundled default rig when `path` is None); errors name the file and camera.

    With `check_coverage` (False: a rig not yet registered to the table, as `ttbot calibrate` writes it),
    a rig without stereo pairs, or whose pairs see less than `MIN_ROBOT_HALF_SEEN` of the robot's half,
    is a `ConfigError`.
    """
    p = bundled_rig_path() if path is None else Path(path)
    data = read_mapping(p)
    known = {"cameras", "pairs", "trigger_hz", "exposure_s"}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(f"{p}: unknown keys {unknown}; known: {sorted(known)}")
    cams_raw = data.get("cameras")
    if not isinstance(cams_raw, list) or not cams_raw:
        raise ConfigError(f"{p}: `cameras` must be a non-empty list")
    cameras = []
    for i, raw in enumerate(cams_raw):
        if not isinstance(raw, dict):
            raise ConfigError(f"{p}: cameras[{i}] must be a mapping")
        extra = sorted(set(raw) - {"name", "width", "height", "K", "dist", "R", "t"})
        if extra:
            raise ConfigError(f"{p}: cameras[{i}]: unknown keys {extra}")
        try:
            cameras.append(
                Camera(
                    name=str(raw["name"]),
                    width=int(raw["width"]),
                    height=int(raw["height"]),
                    K=np.asarray(raw["K"], dtype=np.float64),
                    dist=np.asarray(raw.get("dist", [0.0] * 5), dtype=np.float64),
                    R=np.asarray(raw.get("R", np.eye(3)), dtype=np.float64),
                    t=np.asarray(raw.get("t", [0.0, 0.0, 0.0]), dtype=np.float64),
                )
            )
        except KeyError as exc:
            raise ConfigError(f"{p}: cameras[{i}] lacks {exc.args[0]!r}") from exc
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"{p}: cameras[{i}]: {exc}") from exc
    pairs = data.get("pairs", [])
    if not isinstance(pairs, list) or not all(isinstance(q, list) and len(q) == 2 for q in pairs):
        raise ConfigError(f"{p}: `pairs` must be a list of [first, second] camera names")
    try:
        rig = Rig(
            cameras=tuple(cameras),
            pairs=tuple((a, b) for a, b in pairs),
            trigger_hz=_number(data, "trigger_hz", 200.0),
            exposure_s=_number(data, "exposure_s", 0.001),
        )
    except ConfigError as exc:
        raise ConfigError(f"{p}: {exc}") from exc
    if check_coverage:
        _check_coverage(rig, p)
    return rig


def _number(data: dict[str, Any], key: str, default: float) -> float:
    value = data.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"`{key}` = {value!r}: must be a number")
    return float(value)


def _check_coverage(rig: Rig, path: Path) -> None:
    if not rig.pairs:
        raise ConfigError(f"{path}: no stereo pairs; list at least one [first, second] under `pairs`")
    seen = rig.stereo_coverage(robot_half_grid())
    if seen < MIN_ROBOT_HALF_SEEN:
        raise ConfigError(
            f"{path}: its stereo pairs see {100 * seen:.0f} % of the robot's half (x in [-1.37, 0] m, "
            f"2-50 cm above the table), need >= {100 * MIN_ROBOT_HALF_SEEN:.0f} %; are its cameras "
            "registered to the table's frame?"
        )


def rig_to_dict(rig: Rig) -> dict[str, Any]:
    """The rig as plain lists and numbers (the YAML layout)."""

    def rows(a: np.ndarray) -> list[Any]:
        return [[float(f"{v:.10g}") for v in r] for r in np.atleast_2d(a)]

    return {
        "trigger_hz": float(rig.trigger_hz),
        "exposure_s": float(rig.exposure_s),
        "cameras": [
            {
                "name": c.name,
                "width": c.width,
                "height": c.height,
                "K": rows(c.K),
                "dist": rows(c.dist)[0],
                "R": rows(c.R),
                "t": rows(c.t)[0],
            }
            for c in rig.cameras
        ],
        "pairs": [[a, b] for a, b in rig.pairs],
    }


def save_rig(rig: Rig, path: str | Path, comment: str = "") -> None:
    """Write `rig` as a documented YAML rig file (a comment header, then the fields)."""
    text = _HEADER + "".join(f"# {line}\n" for line in comment.splitlines())
    text += yaml.safe_dump(rig_to_dict(rig), sort_keys=False, default_flow_style=None, width=120)
    Path(path).write_text(text)
