"""Faults injected into a trial where they happen on a real robot (`ttbot trials --fault NAME=VALUE`).

- `frame_drop=P`: each camera image is lost with probability P (a dropped USB/GigE frame);
- `blind=S`: one camera, drawn per trial, sees nothing for S seconds of the ball's approach (a player,
  a reflection, a cable in front of it), starting at a time drawn in [`BLIND_START_S`] of the trial;
- `outliers=P`: with probability P a camera's image shows the ball somewhere else instead (another
  orange thing where the ball should be: the detector finds a false ball), or, with `projected`
  cameras, a detected pixel anywhere in the image;
- `delay=MS`: the perception of each frame takes up to MS milliseconds longer, drawn per frame: the
  command caused by that frame takes effect that much later (lockstep; with `--realtime` the
  compute's own latency is already real, and this fault is refused);
- `torque_noise=F`: every 1 ms step, each motor's torque is disturbed by a normal of F times its
  limit, the sum clipped to the limit (a noisy current loop, an unmodelled load);
- `loss=P`: each message a real rig and arm send over the network (camera frames, observations,
  predictions, arm states, commands: `ttbot.loss.LOSSY`) is lost with probability P, by the
  publishing node's own bus (`ttbot.loss.LossModel`); a node whose input of a frame is lost goes
  on without it (the predictor without that observation, the planner on the arm's previous state, the
  arm on its last command), and in lockstep the simulator does not wait for a frame it lost;
- `restart=NODE` (perception, predictor or planner): once per trial, at a time drawn in
  [`BLIND_START_S`] of the ball's approach, the node is stopped with its Zenoh session closed (all
  it knew is gone) and a new one is started in its place (lockstep, node threads: the world waits
  for the new node to announce itself, so the fault costs the node its state, not ball time).

Each draw comes from the trial's own generator (`Faults.rng`), so a seed gives the same faults, and the
same trials, on every run (message loss: a hash of the run's seed, the key, the trial and the frame, so
that every process draws alike). What was injected is counted per trial (`FaultCounts`; the messages
lost, per key, in the run's message counts).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, fields

import numpy as np

from ttbot.config import check_range
from ttbot.errors import ConfigError

BLIND_START_S = (0.05, 0.30)  # [s] after the trial's start: the ball is on its way to the robot
OUTLIER_BOX_M = ((-1.5, -0.8, 0.05), (1.5, 0.8, 0.6))  # where a false ball is drawn [m], world frame
# `--fault` name -> `Faults` field
_NAMES = {
    "frame_drop": "frame_drop",
    "blind": "blind_s",
    "outliers": "outliers",
    "delay": "delay_ms",
    "torque_noise": "torque_noise",
    "loss": "loss",
}
RESTARTABLE = ("perception", "predictor", "planner")  # the nodes `restart=NODE` may name


@dataclass(frozen=True, kw_only=True)
class Faults:
    """The faults of a run (module docstring); all zero: none.

    Attributes:
        frame_drop: probability that a camera image is lost [-].
        blind_s: how long one camera sees nothing during the approach [s].
        outliers: probability that a camera shows a false ball in place of the ball [-].
        delay_ms: the largest extra perception latency, drawn uniformly per frame [ms].
        torque_noise: standard deviation of the torque disturbance, as a share of each limit [-].
        loss: probability that a network message of the rig or the arm is lost [-].
        restart: the node stopped and started again once per trial ("" = none).
    """

    frame_drop: float = 0.0
    blind_s: float = 0.0
    outliers: float = 0.0
    delay_ms: float = 0.0
    torque_noise: float = 0.0
    loss: float = 0.0
    restart: str = ""

    def __post_init__(self) -> None:
        check_range(self, "frame_drop", 0.0, 1.0)
        check_range(self, "blind_s", 0.0, 3.0)
        check_range(self, "outliers", 0.0, 1.0)
        check_range(self, "delay_ms", 0.0, 500.0)
        check_range(self, "torque_noise", 0.0, 1.0)
        check_range(self, "loss", 0.0, 0.5)
        if self.restart not in ("", *RESTARTABLE):
            raise ConfigError(
                f"Faults.restart = {self.restart!r}: restart a node, one of {', '.join(RESTARTABLE)}"
            )

    @staticmethod
    def parse(items: Sequence[str]) -> Faults:
        """Faults from `--fault NAME=VALUE` items (names: frame_drop, blind, outliers, delay,
        torque_noise, loss); a bad item is a ConfigError naming it and what is allowed."""
        values: dict[str, float | str] = {}
        for item in items:
            name, sep, text = item.partition("=")
            if name == "restart" and sep:  # a node's name, checked with the rest by `Faults`
                values["restart"] = text
                continue
            if not sep or name not in _NAMES:
                raise ConfigError(
                    f"--fault {item!r}: expected NAME=VALUE with NAME one of {', '.join(_NAMES)}, restart"
                )
            try:
                value = float(text)
            except ValueError:
                raise ConfigError(f"--fault {item}: {text!r} is not a number") from None
            if not math.isfinite(value):
                raise ConfigError(f"--fault {item}: the value must be finite")
            values[_NAMES[name]] = value
        return Faults(**values)  # type: ignore[arg-type]

    @property
    def any(self) -> bool:
        """Whether any fault is injected."""
        return any(getattr(self, f.name) for f in fields(self))

    def items(self) -> list[str]:
        """The faults set, as `--fault` items ("frame_drop=0.1", "restart=predictor"); [] for none."""
        return [
            f"{k}={v:g}" if not isinstance(v, str) else f"{k}={v}" for k, v in self.as_dict().items() if v
        ]

    def as_dict(self) -> dict[str, float | str]:
        """The faults by their `--fault` names (a JSON-ready copy; `restart`, a node's name, when set)."""
        levels: dict[str, float | str] = {name: getattr(self, attr) for name, attr in _NAMES.items()}
        return {**levels, "restart": self.restart} if self.restart else levels


@dataclass
class FaultCounts:
    """What one trial's faults injected: camera images lost (`frame_drop`), images a blind camera did
    not see, false balls shown, frames whose perception was delayed, motor steps disturbed, and (`loss`)
    the simulator's frame sets lost on their way to perception and the planner's commands lost on their
    way to the arm [-] (every key's losses: the run's message counts, `lost_by_fault`), and the nodes
    restarted (`restart`)."""

    frames_dropped: int = 0
    blind_frames: int = 0
    outliers: int = 0
    delayed_frames: int = 0
    torque_steps: int = 0
    frames_lost: int = 0
    commands_lost: int = 0
    restarts: int = 0

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


@dataclass
class TrialFaults:
    """The faults of one trial: its generator, the blind camera's window, and what was injected."""

    faults: Faults
    rng: np.random.Generator
    blind_camera: str = ""
    blind_window_s: tuple[float, float] = (math.inf, math.inf)
    restart_t: float = math.inf  # when `faults.restart`'s node is restarted [s] of the trial
    counts: FaultCounts = field(default_factory=FaultCounts)

    @staticmethod
    def draw(faults: Faults, seed: int, cameras: Sequence[str]) -> TrialFaults:
        """The trial's faults: its own generator from `seed`, and the blind camera and window."""
        rng = np.random.default_rng([seed, 29])
        tf = TrialFaults(faults, rng)
        if faults.blind_s > 0 and cameras:
            tf.blind_camera = cameras[int(rng.integers(len(cameras)))]
            start = float(rng.uniform(*BLIND_START_S))
            tf.blind_window_s = (start, start + faults.blind_s)
        if faults.restart:
            tf.restart_t = float(np.random.default_rng([seed, 31]).uniform(*BLIND_START_S))
        return tf

    def lost(self, camera: str, t: float) -> bool:
        """Whether `camera`'s image at `t` [s] is lost (dropped, or the camera blind then); counted."""
        lo, hi = self.blind_window_s
        if camera == self.blind_camera and lo <= t < hi:
            self.counts.blind_frames += 1
            return True
        if self.faults.frame_drop and self.rng.random() < self.faults.frame_drop:
            self.counts.frames_dropped += 1
            return True
        return False

    def false_ball(self) -> np.ndarray | None:
        """Where a camera shows a false ball instead of the ball [m] (world frame), or None; counted."""
        if not self.faults.outliers or self.rng.random() >= self.faults.outliers:
            return None
        self.counts.outliers += 1
        lo, hi = OUTLIER_BOX_M
        return self.rng.uniform(lo, hi)

    def delay_s(self) -> float:
        """The extra perception latency of one frame [s] (0 without the fault); counted."""
        if not self.faults.delay_ms:
            return 0.0
        self.counts.delayed_frames += 1
        return float(self.rng.uniform(0.0, self.faults.delay_ms)) / 1000.0

    def torque(self, tau: np.ndarray, tau_max: np.ndarray) -> np.ndarray:
        """The motor torques `tau` [N m] disturbed by the fault, clipped to +-`tau_max`; counted."""
        if not self.faults.torque_noise:
            return tau
        self.counts.torque_steps += 1
        noisy = tau + self.rng.normal(0.0, self.faults.torque_noise, size=tau.shape) * tau_max
        return np.clip(noisy, -tau_max, tau_max)
