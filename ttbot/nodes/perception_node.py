"""Perception node: camera frames (`FrameSet`) in, `BallObservation`s out."""

from __future__ import annotations

import struct

import numpy as np

from perception.rig import load_rig
from perception.tracker import Tracker
from ttbot.errors import DecodeError
from ttbot.messages import FrameSet
from ttbot.nodes.base import LockstepNode
from ttbot.nodes.config import NodeConfig
from ttbot.transport import Bus, Latest, Queue

RAW_HEADER = struct.Struct("<III")  # height, width, channels


def encode_image(img: np.ndarray) -> bytes:
    """Raw uint8 image bytes with a (h, w, c) header: no compression, no loss, no CPU spent."""
    h, w = img.shape[:2]
    c = 1 if img.ndim == 2 else img.shape[2]
    return RAW_HEADER.pack(h, w, c) + np.ascontiguousarray(img, dtype=np.uint8).tobytes()


def decode_image(data: bytes) -> np.ndarray | None:
    """The image in `data` (raw with header, or PNG/JPEG), None for b""."""
    if not data:
        return None
    if data[:4] in (b"\x89PNG", b"\xff\xd8\xff\xe0", b"\xff\xd8\xff\xe1", b"\xff\xd8\xff\xdb"):
        import cv2

        img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
        if img is None:
            raise DecodeError("an image payload could not be decoded")
        return img
    if len(data) < RAW_HEADER.size:
        raise DecodeError("image payload shorter than its header")
    h, w, c = RAW_HEADER.unpack_from(data)
    if len(data) != RAW_HEADER.size + h * w * c or c not in (1, 3):
        raise DecodeError(f"raw image payload of {len(data)} bytes does not hold {h}x{w}x{c}")
    arr = np.frombuffer(data, np.uint8, offset=RAW_HEADER.size).reshape(h, w, c)
    return arr[:, :, 0] if c == 1 else arr


class PerceptionNode(LockstepNode):
    """Runs the rig's `Tracker` on each trigger's frames (or detected pixels)."""

    name = "perception"

    def __init__(self, bus: Bus, config: NodeConfig) -> None:
        super().__init__(bus, config)
        import cv2

        # one OpenCV thread: its idle worker threads otherwise spin beside torch's and the planner's, which
        # slowed the predictor's LSTM thirty-fold in a shared process (measured: 33 ms against 1 ms)
        cv2.setNumThreads(1)
        self.rig = load_rig(config.rig or None)
        self.tracker = Tracker(self.rig)
        self.frames = bus.latest("frames", FrameSet) if config.free else bus.queue("frames", FrameSet)
        self.obs_pub = bus.publisher("observation")

    def upstream(self) -> Queue[FrameSet] | Latest[FrameSet]:
        return self.frames

    def new_trial(self, trial: int) -> None:
        self.tracker = Tracker(self.rig, self.tracker.config)  # new scene: new backgrounds to learn

    def step(self, fs: FrameSet) -> bool:
        if any(fs.images):
            frames = {c: decode_image(b) for c, b in zip(fs.cameras, fs.images, strict=True)}
            obs = self.tracker.process(fs.t, fs.seq, frames)
        else:
            obs = self.tracker.process_pixels(fs.t, fs.seq, dict(zip(fs.cameras, fs.pixels, strict=True)))
        if obs is None:
            return False
        self.obs_pub.put(obs)
        return True
