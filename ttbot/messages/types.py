"""The message types the bus defines itself (the domain values it carries live beside their code:
`ttbot.messages`).

Node control: `Heartbeat` (liveness), `Ack` (lockstep hand-over), `TrialInfo` (a trial starts).
Arm: `ArmCommand` (supervisory commands). Planning: `PlanSummary`. Cameras: `FrameSet`.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Heartbeat:
    """A node's liveness: time [s], node name, sequence number, status text."""

    t: float
    node: str
    seq: int
    status: str


@dataclass(frozen=True)
class ArmCommand:
    """A supervisory command to the arm: `estop` (always wins), `stop` (brake), `resume`; with a reason."""

    t: float
    command: str
    reason: str


@dataclass(frozen=True)
class Ack:
    """A node's "done with frame `seq` of trial `trial`" in lockstep; `has_data`: it published a result."""

    t: float
    seq: int
    trial: int
    node: str
    has_data: bool


@dataclass(frozen=True)
class TrialInfo:
    """The start of a trial: its number, start time [s], landing target (x, y) [m] and ball-file seed."""

    t: float
    trial: int
    target: tuple[float, float]
    seed: int


@dataclass(frozen=True)
class PlanSummary:
    """What the planner decided for frame `seq` of trial `trial`.

    Attributes:
        t: trigger time of the frame [s]. seq, trial: the frame.
        status: "planned", "committed" (keeps the swing under way), or why there is no plan.
        hit_t: planned contact time [s] (NaN if none). hit_pos: ball centre at contact [m] (NaN if none).
        racket_vel: racket velocity at contact [m/s] (NaN if none).
        plan_ms: wall time the planner spent on this frame [ms].
    """

    t: float
    seq: int
    trial: int
    status: str
    hit_t: float
    hit_pos: tuple[float, float, float]
    racket_vel: tuple[float, float, float]
    plan_ms: float


@dataclass(frozen=True)
class FrameSet:
    """One trigger's camera data.

    Attributes:
        t: trigger time [s]. seq: frame number. trial: trial number (0 outside trials).
        cameras: camera names.
        pixels: per camera the ball's detected centre (u, v) [px], or None (no detection / dropped frame);
            used by the `projected` camera mode, where the simulator stands in for the detector.
        images: per camera an encoded image (PNG/JPEG bytes, or raw `h w c` uint8 with a 12-byte header),
            or b"" for none.
    """

    t: float
    seq: int
    trial: int
    cameras: tuple[str, ...]
    pixels: tuple[tuple[float, float] | None, ...]
    images: tuple[bytes, ...]
