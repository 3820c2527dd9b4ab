"""`ttbot view FILE.mcap --out PNG`: one recorded trial drawn with matplotlib, read back from the file.

What the Foxglove app's 3D panel would show, as a picture for places where
the app cannot run: the table, the ball's true path (`/truth/ball`), the
observed positions and a few of the predicted paths (the raw
`BallObservation`s and `BallPrediction`s), the planned hit point (the last
`PlanSummary` with one) and the arm's link frames at contact, composed from
the `FrameTransforms` on `/tf`; beside it a side view (x, z) with the 2-sigma
band of the last prediction before contact (`scene.position_covariances`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import ttbot.recording.format as fmt
from perception.observation import BallObservation
from prediction.table import HALF_LENGTH_M, HALF_WIDTH_M, NET_HEIGHT_M
from prediction.types import BallPrediction
from ttbot.errors import InputError
from ttbot.messages import PlanSummary
from ttbot.recording.scene import SIGMAS, position_covariances

PATHS_DRAWN = 6  # predicted paths drawn, evenly spread over the trial's predictions
AXIS_M = 0.08  # length of a drawn link frame's axes [m]
Pose = tuple[np.ndarray, np.ndarray]  # (position [m], rotation) in the world frame


@dataclass
class RecordedTrial:
    """What `view` draws of one trial, read back from a recording (times: sim time [s])."""

    trial: int
    outcome: dict[str, Any] | None = None
    truth_t: list[float] = field(default_factory=list)
    truth_log: list[int] = field(default_factory=list)  # log time [ns] of each truth row
    truth: list[np.ndarray] = field(default_factory=list)
    observations: list[np.ndarray] = field(default_factory=list)
    predictions: list[BallPrediction] = field(default_factory=list)
    plans: list[PlanSummary] = field(default_factory=list)
    arm: list[tuple[int, dict[str, Pose], dict[str, str]]] = field(
        default_factory=list
    )  # (log, poses, parents)


def world_poses(transforms: Any) -> tuple[dict[str, Pose], dict[str, str]]:
    """Each child frame's pose in the world frame from a decoded `FrameTransforms`, and its parent."""
    from scipy.spatial.transform import Rotation

    local, parents = {}, {}
    for tf in transforms.transforms:
        t, r = tf.translation, tf.rotation
        local[tf.child_frame_id] = (
            np.array([t.x, t.y, t.z]),
            Rotation.from_quat([r.x, r.y, r.z, r.w]).as_matrix(),
        )
        parents[tf.child_frame_id] = tf.parent_frame_id
    world: dict[str, Pose] = {fmt.WORLD_FRAME: (np.zeros(3), np.eye(3))}

    def resolve(name: str) -> Pose:
        if name not in world:
            p_pos, p_rot = resolve(parents[name])
            pos, rot = local[name]
            world[name] = (p_pos + p_rot @ pos, p_rot @ rot)
        return world[name]

    for name in local:
        resolve(name)
    del world[fmt.WORLD_FRAME]
    return world, parents


def load_trial(path: str | Path, trial: int | None = None) -> RecordedTrial:
    """Trial `trial` (default: the first) of a recording."""
    spans = fmt.trial_spans(path)
    if not spans:
        raise InputError(f"{path}: no trial in the recording (no TrialInfo)")
    chosen = [s for s in spans if trial is None or s[0] == trial]
    if not chosen:
        raise InputError(f"{path}: no trial {trial}; trials {[s[0] for s in spans]}")
    number, start, end = chosen[0]
    out = RecordedTrial(trial=number)
    for m in fmt.read_messages(path, start_ns=start, end_ns=end):
        msg, topic = m.decoded_message, m.channel.topic
        if topic == fmt.TRUTH_BALL and msg["trial"] == number:
            out.truth_t.append(msg["t"])
            out.truth_log.append(m.message.log_time)
            out.truth.append(np.array(msg["pos"]))
        elif topic == fmt.TRUTH_TRIAL and msg["trial"] == number:
            out.outcome = msg
        elif topic == fmt.TRANSFORMS:
            out.arm.append((m.message.log_time, *world_poses(msg)))
        elif isinstance(msg, BallObservation):
            out.observations.append(msg.xyz)
        elif isinstance(msg, BallPrediction):
            out.predictions.append(msg)
        elif isinstance(msg, PlanSummary) and msg.trial == number:
            out.plans.append(msg)
    return out


def _contact_time(rec: RecordedTrial) -> float | None:
    """Sim time [s] of the racket contact, else of the last planned hit, else None."""
    if rec.outcome is not None and rec.outcome.get("hit_time") is not None:
        return float(rec.outcome["hit_time"])
    planned = [p.hit_t for p in rec.plans if not math.isnan(p.hit_t)]
    return planned[-1] if planned else None


def _arm_at(rec: RecordedTrial, t: float | None) -> tuple[dict[str, Pose], dict[str, str]] | None:
    """The arm's link poses nearest in log time to the truth row nearest sim time `t` (None: the last)."""
    if not rec.arm:
        return None
    if t is None or not rec.truth_t:
        return rec.arm[-1][1:]
    log = rec.truth_log[int(np.argmin(np.abs(np.array(rec.truth_t) - t)))]
    k = int(np.argmin([abs(a[0] - log) for a in rec.arm]))
    return rec.arm[k][1:]


def plot_trial(rec: RecordedTrial, out: str | Path) -> Path:
    """Draw a recorded trial (module docstring) into the PNG `out`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(14, 6))
    grid = fig.add_gridspec(1, 2, width_ratios=(1.35, 1))
    ax = fig.add_subplot(grid[0], projection="3d")
    side = fig.add_subplot(grid[1])
    _table(ax, side)
    contact_t = _contact_time(rec)
    _predictions(ax, side, rec, contact_t)
    _ball(ax, side, rec)
    arm = _arm_at(rec, contact_t)
    if arm is not None:
        _arm(ax, side, *arm)
    outcome = rec.outcome["outcome"] if rec.outcome else "?"
    when = f", arm at t = {contact_t:.3f} s" if contact_t is not None else ""
    fig.suptitle(f"recorded trial {rec.trial}: {outcome}{when}")
    _frame_views(ax, side)
    fig.tight_layout()
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _predictions(ax: Any, side: Any, rec: RecordedTrial, contact_t: float | None) -> None:
    """`PATHS_DRAWN` of the incoming flight's predictions (those before the contact at `contact_t` [s],
    which the planner planned on), in shades of green from light (early) to dark, and the `SIGMAS` band of
    height [m] of the last one in the side view."""
    from matplotlib import colormaps

    greens = colormaps["Greens"]
    with_samples = [p for p in rec.predictions if p.times.size and (contact_t is None or p.t < contact_t)]
    picks = (
        sorted({int(k) for k in np.linspace(0, len(with_samples) - 1, PATHS_DRAWN).round()})
        if with_samples
        else []
    )
    for n, k in enumerate(picks):
        p = with_samples[k]
        shade = greens(0.35 + 0.6 * (n + 1) / len(picks))
        label = "predicted paths (light: early)" if n == len(picks) - 1 else None
        ax.plot(*p.samples.T, color=shade, lw=1.0, label=label)
        side.plot(p.samples[:, 0], p.samples[:, 2], color=shade, lw=1.0, label=label)
    if with_samples:
        p = with_samples[-1]
        sigma_z = np.sqrt(np.maximum(position_covariances(p, p.times)[:, 2, 2], 0.0))
        z = p.samples[:, 2]
        side.fill_between(
            p.samples[:, 0],
            z - SIGMAS * sigma_z,
            z + SIGMAS * sigma_z,
            color="green",
            alpha=0.2,
            label=f"{SIGMAS:.0f}-sigma band, last prediction before contact",
        )


def _ball(ax: Any, side: Any, rec: RecordedTrial) -> None:
    """The observed ball positions [m], its true path, and the last planned hit point."""
    truth = np.array(rec.truth).reshape(-1, 3)
    obs = np.array(rec.observations).reshape(-1, 3)
    if len(obs):
        ax.scatter(*obs.T, s=2, color="royalblue", alpha=0.5, label="observed")
        side.scatter(obs[:, 0], obs[:, 2], s=2, color="royalblue", alpha=0.5, label="observed")
    if len(truth):
        ax.plot(*truth.T, color="darkorange", lw=1.8, label="ball, true path")
        side.plot(truth[:, 0], truth[:, 2], color="darkorange", lw=1.8, label="ball, true path")
    planned = [p for p in rec.plans if not math.isnan(p.hit_t)]
    if planned:
        hit = np.array(planned[-1].hit_pos)
        ax.scatter(*hit, s=120, marker="*", color="gold", edgecolor="k", label="planned hit point", zorder=5)
        side.scatter(
            hit[0], hit[2], s=160, marker="*", color="gold", edgecolor="k", label="planned hit point"
        )


def _frame_views(ax: Any, side: Any) -> None:
    """The limits [m], labels, view angle and legends of the 3D view `ax` and the side view (x, z)."""
    ax.set(xlim=(-2.4, 1.4), ylim=(-0.9, 0.9), zlim=(-0.1, 1.0))
    ax.set_xlabel("x [m]", labelpad=10)
    ax.set_ylabel("y [m]", labelpad=6)
    ax.set_zlabel("z [m]")
    ax.set_box_aspect((3.8, 1.8, 1.1), zoom=1.25)
    ax.view_init(elev=24, azim=-62)
    ax.legend(loc="upper left", fontsize=7)
    side.set(xlabel="x [m]", ylabel="z [m]", xlim=(-2.4, 1.4), ylim=(-0.1, 1.0), title="side view")
    side.yaxis.set_label_position("right")  # clear of the 3D view's z axis
    side.yaxis.tick_right()
    side.set_aspect("equal")
    side.legend(loc="upper right", fontsize=7)


def _table(ax: Any, side: Any) -> None:
    x, y = HALF_LENGTH_M, HALF_WIDTH_M
    ax.plot([-x, x, x, -x, -x], [-y, -y, y, y, -y], [0, 0, 0, 0, 0], color="navy", lw=1.2)
    ax.plot([0, 0, 0, 0], [-y, -y, y, y], [0, NET_HEIGHT_M, NET_HEIGHT_M, 0], color="gray", lw=1.0)
    side.plot([-x, x], [0, 0], color="navy", lw=3)
    side.plot([0, 0], [0, NET_HEIGHT_M], color="gray", lw=2)


def _arm(ax: Any, side: Any, poses: dict[str, Pose], parents: dict[str, str]) -> None:
    """The links as segments from each parent's origin, and each link frame's axes (x red, y green,
    z blue)."""
    for name, (pos, rot) in poses.items():
        parent = parents.get(name)
        if parent in poses:
            seg = np.array([poses[parent][0], pos])
            ax.plot(*seg.T, color="dimgray", lw=2.5)
            side.plot(seg[:, 0], seg[:, 2], color="dimgray", lw=2.5)
        for axis, color in zip(rot.T, ("r", "g", "b"), strict=True):
            tip = pos + AXIS_M * axis
            ax.plot(*np.array([pos, tip]).T, color=color, lw=1.0)
    ax.plot([], [], color="dimgray", lw=2.5, label="arm links (frames: x red, y green, z blue)")
