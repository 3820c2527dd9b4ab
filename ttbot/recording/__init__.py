"""Recording, live viewing and replay of a ttbot Zenoh network, in MCAP and Foxglove's formats.

A `Recorder` is its own Zenoh session, subscribed to `<prefix>/**`. It logs,
through the Foxglove SDK, on one Foxglove context:

* every sample that crossed Zenoh, as it was on the wire: one channel per
  key and message class, topic = the Zenoh key, message encoding `ttbot`,
  schema `ttbot.<Class>` (encoding `ttbot`, data: the class's fields, kind
  and wire version, `format.ttbot_schema`); a payload that does not decode
  goes to `ttbot/undecodable/<key>` as it came. Every raw channel names its
  key in the channel metadata (`zenoh_key`), and each message's `log_time`
  is its receive time [ns since the epoch];
* the ground truth that only the simulator knows (`trials --record`): the
  ball's true state after each camera trigger on `/truth/ball` and each
  trial's outcome on `/truth/trial` (JSON, with JSON schemas), beside the
  `TrialInfo`s and referee events that cross Zenoh anyway;
* Foxglove's well-known schemas, for the app's 3D, image and log panels
  (`scene.SceneWriter`): `SceneUpdate`s of the ball, the predicted path with
  its uncertainty, the planned hit point and swing, the racket;
  `FrameTransforms` of the arm's links; `CompressedImage`s of every Nth
  camera frame; `Log` lines for heartbeats, trial starts, referee events and
  the nodes' log records.

The context's sinks are an MCAP file (`--record`), a WebSocket server for the
Foxglove app bound to 127.0.0.1 (`--live`), or both. `replay` republishes a
file's raw channels on their keys with their recorded timing; `view` draws a
recorded trial with matplotlib. `format` holds what writer and readers share.
"""

from ttbot.recording.format import read_messages, trial_spans
from ttbot.recording.recorder import Recorder, RecorderConfig
from ttbot.recording.replay import replay

__all__ = ["Recorder", "RecorderConfig", "read_messages", "replay", "trial_spans"]
