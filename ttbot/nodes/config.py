"""The nodes' configuration: what a run of trials and every node share (`NodeSettings`), and what a node
reads (`NodeConfig`), loaded as every config is (`ttbot.config`)."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from prediction.modes import MODES as PREDICTORS
from prediction.table import HALF_LENGTH_M, HALF_WIDTH_M, on_table
from ttbot.config import check, from_mapping, load
from ttbot.errors import ConfigError
from ttbot.loss import LossModel

TEXT_FORMATS = (".toml", ".yaml", ".yml")  # node config files `ttbot.config.load` reads; others are JSON


def one_of(names: Sequence[str]) -> str:
    """What `check` says a field must be, for a field that names one of `names`: "a, b or c"."""
    return f"{', '.join(names[:-1])} or {names[-1]}" if len(names) > 1 else names[0]


@dataclass(frozen=True, kw_only=True)
class NodeSettings:
    """What a run of trials (`ttbot.trials.TrialsConfig`) and the nodes it starts (`NodeConfig`) share.

    Attributes:
        prefix: key-expression prefix.
        rig: rig file ("" = the bundled default).
        robot: robot name.
        predictor: "physics", "lstm" or "hybrid" (`prediction.modes`).
        target: default landing target (x, y) on the opponent's half [m].
        timeout_s: the longest wait for an upstream message in lockstep [s] (wall time).
    """

    prefix: str = "tt"
    rig: str = ""
    robot: str = "kr6"
    predictor: str = "hybrid"
    target: tuple[float, float] = (0.9, 0.0)
    timeout_s: float = 30.0

    def __post_init__(self) -> None:
        check(self.predictor in PREDICTORS, self, "predictor", one_of(PREDICTORS), self.predictor)
        x, y = self.target
        half = f"a point on the opponent's half (0 < x <= {HALF_LENGTH_M}, |y| <= {HALF_WIDTH_M}) [m]"
        check(x > 0 and on_table(x, y), self, "target", half, self.target)

    def node_settings(self) -> dict[str, Any]:
        """These settings alone, by field name (those of a config that has more)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(NodeSettings)}


@dataclass(frozen=True, kw_only=True)
class NodeConfig(NodeSettings):
    """Settings every node reads (handed as JSON to nodes in other processes, `ttbot run --node-config`):
    `NodeSettings`, and

    Attributes:
        latency_s: trigger-to-action latency the planner plans for [s].
        free: free-running (real cameras, a real arm): no lockstep; perception takes the newest frames,
            the planner the newest prediction and arm state, and nothing waits for anything.
        loss: probability that the node's bus loses a network message it publishes (the `loss` fault,
            `ttbot.loss.LossModel`) [-]; 0 = none.
        loss_seed: the seed of those losses (the run's).
    """

    latency_s: float = 0.015
    free: bool = False
    loss: float = 0.0
    loss_seed: int = 0

    def __post_init__(self) -> None:
        super().__post_init__()
        check(0.0 <= self.loss <= 0.5, self, "loss", "a probability in [0, 0.5]", self.loss)

    def loss_model(self) -> LossModel | None:
        """The losses of this node's bus, or None without the fault."""
        return LossModel(self.loss, self.loss_seed) if self.loss > 0 else None

    def to_json(self) -> str:
        return json.dumps(asdict(self))

    @classmethod
    def from_json(cls, text: str, source: str) -> NodeConfig:
        """The config in JSON `text` (`to_json`'s), built as `ttbot.config` builds every config (unknown
        keys are errors); `ConfigError` naming `source` (a file, "stdin") if it is not one."""
        try:
            data = json.loads(text)
        except ValueError as exc:
            raise ConfigError(f"{source}: not a node config: {exc}") from exc
        if not isinstance(data, dict):
            raise ConfigError(f"{source}: not a node config: the top level must be an object of settings")
        return from_mapping(cls, data, where=source)

    @classmethod
    def from_file(cls, path: str | Path) -> NodeConfig:
        """A node config file: TOML or YAML (`TEXT_FORMATS`) through `ttbot.config.load`, any other a JSON
        file (`to_json`'s)."""
        if Path(path).suffix in TEXT_FORMATS:
            return load(cls, path)
        try:
            text = Path(path).read_text()
        except OSError as exc:
            raise ConfigError(f"{path}: not a node config: {exc}") from exc
        return cls.from_json(text, str(path))
