"""Ball files: JSON Lines of incoming balls (DESIGN.md "Ball files").

One ball per line, world frame, SI:
`{"pos": [x, y, z], "vel": [vx, vy, vz], "spin": [wx, wy, wz]}` with an optional
`"target": [x, y]` on the opponent's half (0 < x <= 1.37 m, |y| <= 0.7625 m).
A ball flies no faster than `MAX_SPEED_MPS`. Blank lines and lines starting
with `#` are skipped. Every line is validated before anything runs: a bad line
raises `InputError` naming the file and the line, and no ball of the file is
returned.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from prediction.recorded import json_lines, json_object, vector
from prediction.table import BALL_RADIUS_M, FLOOR_Z_M, HALF_LENGTH_M, HALF_WIDTH_M, on_table
from sim.ball import Ball
from ttbot.errors import InputError

REQUIRED = {"pos": 3, "vel": 3, "spin": 3}
OPTIONAL = {"target": 2}
MAX_SPEED_MPS = 60.0  # [m/s]: twice the fastest recorded smashes (about 30 m/s)


def parse_ball(text: str, where: str) -> Ball:
    """One ball from one JSON line; `where` ("file:line") prefixes every error."""
    return ball_of(json_object(text, where), where)


def ball_of(obj: dict[str, Any], where: str) -> Ball:
    """One ball from one JSON object; `where` ("file:line") prefixes every error."""
    missing = sorted(set(REQUIRED) - set(obj))
    unknown = sorted(set(obj) - set(REQUIRED) - set(OPTIONAL))
    if missing:
        raise InputError(f"{where}: missing key(s) {missing}")
    if unknown:
        raise InputError(f"{where}: unknown key(s) {unknown}; allowed: pos, vel, spin, target")
    values = {
        k: vector(where, k, obj[k], n).tolist() for k, n in {**REQUIRED, **OPTIONAL}.items() if k in obj
    }
    if values["pos"][2] < FLOOR_Z_M + BALL_RADIUS_M:
        raise InputError(
            f"{where}: ball centre z = {values['pos'][2]} m is below the floor (z = {FLOOR_Z_M} m)"
        )
    speed = float(np.linalg.norm(values["vel"]))
    if speed > MAX_SPEED_MPS:
        raise InputError(f"{where}: speed {speed:.6g} m/s is above the {MAX_SPEED_MPS} m/s a ball can fly")
    target = values.get("target")
    if target is not None and not (target[0] > 0 and on_table(*target)):
        raise InputError(
            f"{where}: target {target} m is off the opponent's half "
            f"(0 < x <= {HALF_LENGTH_M} m, |y| <= {HALF_WIDTH_M} m)"
        )
    return Ball(
        pos=np.array(values["pos"]),
        vel=np.array(values["vel"]),
        spin=np.array(values["spin"]),
        target=None if target is None else np.array(target),
    )


def read_balls(path: str | Path) -> list[Ball]:
    """All balls of a ball file, in order; raises `InputError` (file:line) on the first bad line."""
    return [ball_of(obj, where) for _, where, obj in json_lines(path, "ball", "balls")]


def write_balls(path: str | Path, balls: list[Ball]) -> None:
    """Write balls as a ball file (the format `read_balls` reads)."""
    with Path(path).open("w") as f:
        for b in balls:
            row: dict[str, Any] = {"pos": b.pos.tolist(), "vel": b.vel.tolist(), "spin": b.spin.tolist()}
            if b.target is not None:
                row["target"] = b.target.tolist()
            f.write(json.dumps(row) + "\n")
