"""What the recorder writes and the readers rely on: topics, schemas, decoding a recording back.

Raw channels (one per Zenoh key and message class) carry the wire bytes of
`ttbot.messages` with message encoding `ttbot`; their schema (`ttbot_schema`)
names the class, its wire kind and version and its fields, so a file says
what its bytes are without this code. The ground-truth and Foxglove channels
have the topics below. `read_messages` decodes every channel of a file:
`ttbot` payloads with `ttbot.messages.decode`, JSON with `json`, Foxglove's
protobuf schemas with `mcap_protobuf`.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

from mcap.decoder import DecoderFactory
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory

from ttbot import messages
from ttbot.errors import InputError

TTBOT_ENCODING = "ttbot"  # message and schema encoding of the raw channels
UNDECODABLE_SCHEMA = "ttbot.Undecodable"  # payloads that did not decode, kept as they came
KEY_METADATA = "zenoh_key"  # the channel metadata entry naming a raw channel's Zenoh key

TRUTH_BALL = "/truth/ball"  # the ball's true state after each camera trigger (JSON)
TRUTH_TRIAL = "/truth/trial"  # each trial's outcome, as the simulator recorded it (JSON)
SCENE_BALL = "/scene/ball"  # the true ball and the observed one
SCENE_PREDICTION = "/scene/prediction"  # predicted path, 2-sigma ellipsoids, predicted bounce
SCENE_PLAN = "/scene/plan"  # planned hit point, racket velocity, the swing's racket path, the target
SCENE_RACKET = "/scene/racket"  # the racket's blade at the measured joint state
TRANSFORMS = "/tf"  # the arm's link frames (FrameTransforms)
LOG = "/log"  # heartbeats, trial starts, referee events, log records (Log)
CAMERA_PREFIX = "/camera/"  # + camera name: every Nth frame's image (CompressedImage)
WORLD_FRAME = "world"

BALL_TRUTH_SCHEMA = {
    "title": "ttbot.BallTruth",
    "description": "The simulated ball's true state after a camera trigger (world frame, SI)",
    "type": "object",
    "properties": {
        "trial": {"type": "integer"},
        "seq": {"type": "integer", "description": "camera frame number within the trial"},
        "t": {"type": "number", "description": "sim time [s]"},
        "pos": {"type": "array", "items": {"type": "number"}, "description": "[m]"},
        "vel": {"type": "array", "items": {"type": "number"}, "description": "[m/s]"},
        "spin": {"type": "array", "items": {"type": "number"}, "description": "[rad/s]"},
    },
}
TRIAL_TRUTH_SCHEMA = {
    "title": "ttbot.TrialOutcome",
    "description": "One trial as the simulator's referee saw it (sim.referee; world frame, SI)",
    "type": "object",
    "properties": {
        "trial": {"type": "integer"},
        "outcome": {"type": "string"},
        "serve": {"type": "boolean"},
        "target": {"type": "array", "items": {"type": "number"}, "description": "[m]"},
        "ball": {"type": "object", "description": "the incoming ball: pos [m], vel [m/s], spin [rad/s]"},
        "events": {"type": "array", "description": "[t [s], kind, [x, y, z] [m]]"},
        "hit_time": {"type": ["number", "null"], "description": "[s]"},
        "landing": {"type": ["array", "null"], "description": "first opponent-half bounce (x, y) [m]"},
        "planned_hit": {"type": ["array", "null"], "description": "last planned hit point [m]"},
        "frames": {"type": "integer"},
        "commands": {"type": "integer"},
    },
}


def ttbot_schema(cls: type) -> tuple[str, bytes]:
    """The (name, data) of the schema of a raw channel of `cls` (a class of `ttbot.messages.SCHEMAS`)."""
    schema = next(s for s in messages.SCHEMAS if s.cls is cls)
    data = {
        "class": f"{cls.__module__}.{cls.__qualname__}",
        "kind": schema.kind,
        "version": messages.VERSION,
        "fields": [name for name, _ in schema.fields],
        "wire": "b'TT' | kind (u8) | version (u8) | fields, little-endian: ttbot/messages/",
    }
    return f"ttbot.{cls.__name__}", json.dumps(data).encode()


class TTBotDecoderFactory(DecoderFactory):
    """Decodes the raw channels (`ttbot`; those of undecodable payloads stay bytes) and the JSON ones."""

    def decoder_for(self, message_encoding: str, schema: Any) -> Callable[[bytes], Any] | None:
        if message_encoding == TTBOT_ENCODING:
            if schema is not None and schema.name == UNDECODABLE_SCHEMA:
                return bytes
            return messages.decode
        if message_encoding == "json":
            return json.loads
        return None


def read_messages(
    path: str | Path,
    topics: Iterable[str] | None = None,
    start_ns: int | None = None,
    end_ns: int | None = None,
) -> Iterator[Any]:
    """The messages of a recording in log-time order, decoded: `mcap.reader.DecodedMessageTuple`s
    (schema, channel, message, decoded_message), optionally of `topics` only and with
    `start_ns <= log_time < end_ns`. `InputError` if the file is not a readable MCAP file."""
    try:
        with open(path, "rb") as f:
            reader = make_reader(f, decoder_factories=[TTBotDecoderFactory(), ProtobufDecoderFactory()])
            yield from reader.iter_decoded_messages(
                topics=list(topics) if topics is not None else None,
                starting_at=start_ns,
                ending_before=end_ns,
            )
    except (OSError, McapError) as exc:
        raise InputError(f"{path}: not a readable MCAP recording: {exc}") from exc


def topics_of(path: str | Path, schema_name: str) -> list[str]:
    """The topics of a recording whose channels have the schema `schema_name` (from its summary)."""
    try:
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
    except (OSError, McapError) as exc:
        raise InputError(f"{path}: not a readable MCAP recording: {exc}") from exc
    if summary is None:
        raise InputError(f"{path}: an MCAP file without a summary (was it closed?)")
    names = {i: s.name for i, s in summary.schemas.items()}
    return sorted({c.topic for c in summary.channels.values() if names.get(c.schema_id) == schema_name})


def trial_spans(path: str | Path) -> list[tuple[int, int, int]]:
    """(trial, start, end) [ns of log time] of each trial in a recording, from its `TrialInfo`s: a trial
    runs from its `TrialInfo`'s arrival to the next one's (the last one to the end of the file)."""
    starts = [
        (m.decoded_message.trial, m.message.log_time)
        for m in read_messages(path, topics_of(path, "ttbot.TrialInfo"))
    ]
    ends = [t for _, t in starts[1:]] + [2**63 - 1]
    return [(trial, start, end) for (trial, start), end in zip(starts, ends, strict=True)]
