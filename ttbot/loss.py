"""Messages lost on purpose: the `loss=P` fault of `ttbot trials` (`sim.faults`), drawn by each node's
bus (`ttbot.transport.Bus.loss`) alike in every process."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

LOSSY = ("frames", "observation", "prediction", "command", "state")
"""The logical keys a `LossModel` loses messages on: what a real rig and arm send over a network (camera
frames, observations, predictions, commands, arm states). The lockstep hand-overs (acks), trial infos,
heartbeats and the simulator's monitors are the simulation's own scaffolding (or liveness) and never lost."""


@dataclass(frozen=True)
class LossModel:
    """Messages lost on purpose: each message of a `LOSSY` key with probability `p` [-], drawn from
    `seed`, its key (below the prefix), its trial and its frame (a hash, the same in every process and
    under every prefix)."""

    p: float
    seed: int = 0

    def lost(self, key: str, trial: int, seq: int) -> bool:
        """Whether the message of frame `seq` of trial `trial` on `key` (a key below the bus's prefix,
        `camera/frames` say: `Bus.lost`) is lost."""
        if self.p <= 0.0:
            return False
        digest = hashlib.blake2b(f"{self.seed}/{trial}/{seq}/{key}".encode(), digest_size=8).digest()
        return int.from_bytes(digest, "little") / 2.0**64 < self.p
