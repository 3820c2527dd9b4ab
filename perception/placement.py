"""Camera placement: the bundled rigs, and the check that a rig sees the robot's half well.

The placement rule (the one Sony AI's table-tennis work states): every
camera of a pair must see the ball at no less than 5 px radius over the
volume where the robot plays it, here the robot's half of the table,
x in [-1.37, 0] m, y in [-0.80, 0.80] m, from 2 cm to 50 cm above the
surface. With 640x480 sensors that volume fits one frame at 5 px only from
straight above: the default pair hangs 2.4 m over the middle of the robot's
half, 0.6 m apart across the table, each camera turned toward the other
half of the half so that both frame all of it; image "up" points to the net.

`python -m perception.placement` rewrites `perception/rigs/*.yaml` from
these definitions and prints each camera's coverage.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from perception.camera import Camera
from perception.rig import RIGS_DIR, Rig, robot_half_grid, save_rig

FloatArray = NDArray[np.float64]
BALL_RADIUS_M = 0.020  # [m]


class Coverage(NamedTuple):
    """How one camera sees a set of points: fraction in the frame, smallest and largest radius [px]."""

    in_view: float
    min_radius_px: float
    max_radius_px: float


def coverage(camera: Camera, points: FloatArray, radius_m: float = BALL_RADIUS_M) -> Coverage:
    """Fraction of `points` [m] with the ball centre in `camera`'s frame; the ball's radius range [px]."""
    uv = camera.project(points)
    r = camera.ball_radius_px(points, radius_m)
    return Coverage(float(camera.in_view(uv).mean()), float(np.nanmin(r)), float(np.nanmax(r)))


def _overhead_pair(prefix: str, x: float, half_baseline: float, height: float, focal: float) -> list[Camera]:
    return [
        Camera.looking_at(
            name=f"{prefix}{side}",
            position=(x, s * half_baseline, height),
            target=(x, s * half_baseline / 2, 0.2),
            focal_px=focal,
            up=(1.0, 0.0, 0.0),
        )
        for side, s in (("left", 1.0), ("right", -1.0))
    ]


def default_rig() -> Rig:
    """One stereo pair 2.4 m above the robot's half, 0.6 m baseline across the table, f = 640 px, 200 Hz."""
    return Rig(cameras=tuple(_overhead_pair("", -0.685, 0.3, 2.4, 640.0)), pairs=(("left", "right"),))


def three_pairs_rig() -> Rig:
    """The default pair, a pair beside the table (y < 0) and a pair behind the robot, all at 200 Hz.

    The two extra pairs see the robot's half obliquely (some of it at under
    5 px); they are there to exercise the fusion with pairs of unequal depth
    and geometry.
    """
    cams = _overhead_pair("top_", -0.685, 0.3, 2.4, 640.0)
    cams += [
        Camera.looking_at(
            name="side_a", position=(-1.25, -2.3, 1.2), target=(-0.685, 0.0, 0.2), focal_px=640.0
        ),
        Camera.looking_at(
            name="side_b", position=(-0.15, -2.3, 1.2), target=(-0.685, 0.0, 0.2), focal_px=640.0
        ),
        Camera.looking_at(
            name="back_a", position=(-3.3, 0.5, 1.5), target=(-0.685, 0.0, 0.2), focal_px=800.0
        ),
        Camera.looking_at(
            name="back_b", position=(-3.3, -0.5, 1.5), target=(-0.685, 0.0, 0.2), focal_px=800.0
        ),
    ]
    pairs = (("top_left", "top_right"), ("side_a", "side_b"), ("back_a", "back_b"))
    return Rig(cameras=tuple(cams), pairs=pairs)


def full_table_rig() -> Rig:
    """The default pair over the robot's half and its mirror image over the opponent's, all at 200 Hz.

    The far pair sees the ball from the opponent's racket on, so a fast ball is predicted some 0.15 s
    before it reaches the net, where the default pair first sees it: elite shots leave too little time
    otherwise (at 12 m/s the ball crosses the robot's half in about 0.12 s).
    """
    near = _overhead_pair("near_", -0.685, 0.3, 2.4, 640.0)
    far = _overhead_pair("far_", 0.685, 0.3, 2.4, 640.0)
    return Rig(cameras=tuple(near + far), pairs=(("near_left", "near_right"), ("far_left", "far_right")))


RIG_MAKERS = {"default": default_rig, "three_pairs": three_pairs_rig, "full_table": full_table_rig}


def main() -> None:
    """Write the bundled rigs and print their coverage of the robot's half."""
    grid = robot_half_grid()
    for name, make in RIG_MAKERS.items():
        rig = make()
        lines = []
        for cam in rig.cameras:
            c = coverage(cam, grid)
            lines.append(
                f"{cam.name}: robot's half in view {100 * c.in_view:.1f} %, "
                f"ball radius {c.min_radius_px:.1f}-{c.max_radius_px:.1f} px"
            )
        print(f"{name}:\n  " + "\n  ".join(lines))
        doc = (make.__doc__ or "").split("\n")[0]
        comment = f"{doc}\nWritten by `python -m perception.placement`.\n" + "\n".join(lines)
        save_rig(rig, RIGS_DIR / f"{name}.yaml", comment)


if __name__ == "__main__":
    main()
