"""The messages of the bus (DESIGN.md "Messages"): versioned, compact binary, strictly decoded.

Wire format of every message (little-endian):

    b"TT" | kind (u8) | version (u8) | fields...

Each message type has a fixed schema, a list of (field, codec); the codecs
(`codec`: f64, u32, strings, vectors, arrays, optional values, bytes) check
every length against the remaining bytes and that every float is finite, and
decoding checks the magic, the kind, the version and that nothing is left
over; any failure raises `DecodeError`, so a node counts and drops the payload
and never hands a NaN on. Absent optional values decode to NaN in the domain
objects' documented "none" slots (`BallPrediction.bounce_t` etc.), never from
the wire.

Domain values (`perception.BallObservation`, `prediction.BallPrediction`,
`robots.JointTrajectory`, `robots.JointState`, `sim.referee.TrialEvent`) are
encoded as they are; `Heartbeat`, `ArmCommand`, `FrameSet` (one trigger's
camera data, from the simulator or a camera driver), `Ack` (lockstep
hand-over), `TrialInfo` and `PlanSummary` are defined here (`types`).

The bus's own message types, `encode`, `decode` and `SCHEMAS` are imported
from here. Where each part lives: `types` (the message types above), `codec`
(the primitive codecs), `schemas` (each kind's number, fields and checks:
`SCHEMAS`), `wire` (`encode`, `decode`, `MAGIC`, `VERSION`).
"""

from ttbot.messages.schemas import SCHEMAS, Schema
from ttbot.messages.types import Ack, ArmCommand, FrameSet, Heartbeat, PlanSummary, TrialInfo
from ttbot.messages.wire import MAGIC, VERSION, decode, encode

__all__ = [
    "MAGIC",
    "SCHEMAS",
    "VERSION",
    "Ack",
    "ArmCommand",
    "FrameSet",
    "Heartbeat",
    "PlanSummary",
    "Schema",
    "TrialInfo",
    "decode",
    "encode",
]
