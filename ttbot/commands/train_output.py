"""What a `ttbot train` run shows and writes: its progress bars, the weights file and its card.

The card (FILE.json beside the weights FILE) holds the weights' file name and hash, the command that
reproduces them, the data, the networks' and the training's settings, the metrics per network, the
figures the run measured, torch's version and the run's seconds.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from prediction.lstm import DualLSTM
    from prediction.train import TrainConfig


class Bars:
    """tqdm progress bars on stderr, one per network trained in turn."""

    def __init__(self, steps: int) -> None:
        self.steps = steps
        self.bars: dict = {}

    def __call__(self, name: str, step: int, loss: float) -> None:
        from tqdm import tqdm

        if name not in self.bars:
            self.close()
            self.bars[name] = tqdm(total=self.steps, desc=f"{name:6s}", unit="step", file=sys.stderr)
        self.bars[name].update(1)
        if step % 200 == 0:
            self.bars[name].set_postfix(loss=f"{loss:.3f}")

    def close(self) -> None:
        for b in self.bars.values():
            b.close()


def save_weights(model: DualLSTM, path: str) -> Path:
    """Write the dual LSTM `model`'s weights to `path` (`prediction.lstm.save`, the folder made)."""
    from prediction import lstm

    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    lstm.save(model, str(out))
    return out


def write_card(
    out: Path, command: str, data: dict, cfg: TrainConfig, metrics: dict, figures: dict, t0: float
) -> dict[str, Any]:
    """Write the card of the weights `out` beside them (module doc) and return it: `command`, `data`,
    the training settings `cfg` (`prediction.train.TrainConfig`), the `metrics` per network and the
    `figures` measured, the seconds counted from `t0` (`time.perf_counter`)."""
    import hashlib
    from dataclasses import asdict

    import torch

    from prediction import lstm

    card = {
        "file": out.name,
        "sha256": hashlib.sha256(out.read_bytes()).hexdigest(),
        "command": command,
        "data": data,
        "networks": asdict(lstm.LSTMConfig()),
        "training": asdict(cfg),
        "metrics": metrics,
        **figures,
        "torch": torch.__version__,
        "seconds": round(time.perf_counter() - t0, 1),
    }
    out.with_suffix(".json").write_text(json.dumps(card, indent=2) + "\n")
    return card
