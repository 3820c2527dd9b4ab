"""The campaign file and its cells: every combination of the grid's values, on the shared options.

Keys are `ttbot trials`' options with `_` for `-` (`CELL_OPTIONS`): at the top level `n` (balls per
cell) and `seed`, in `[base]` any option every cell shares, in `[grid]` a list of values for each
option to vary. Each value is checked as `TrialsConfig` checks it, and distributions, robots, ball
and rig files are looked up, so that a bad file fails in one line before any trial runs.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sim.faults import Faults
from ttbot.config import read_mapping
from ttbot.errors import ConfigError, TTBotError
from ttbot.trials import TrialsConfig

# how trials run, not which: the command's options, and the recording's (a campaign records nothing)
RUN_OPTIONS = (
    "workers",
    "zenoh_config",
    "prefix",
    "record",
    "live",
    "live_port",
    "image_every",
    "record_images",
)
CELL_OPTIONS = tuple(f.name for f in dataclasses.fields(TrialsConfig) if f.name not in RUN_OPTIONS)
FILE_OPTIONS = ("balls", "rig")  # paths, relative to the campaign file's folder
FILE_KEYS = ("n", "seed", "base", "grid")
BALL_MODEL_ENV = "TTBOT_BALL_MODEL"  # prediction.coefficients.BALL_MODEL_ENV, not imported: that loads it
_DEFAULTS = {f.name: getattr(TrialsConfig(), f.name) for f in dataclasses.fields(TrialsConfig)}
_KINDS = {bool: "true or false", int: "an integer", float: "a number", str: "a string"}


@dataclass(frozen=True)
class Cell:
    """One configuration of a campaign's grid.

    Attributes:
        options: the options the file gives this cell (top level, `[base]`, its grid values), as written
            (faults as their `--fault` items).
        config: the `TrialsConfig` its trials run under (ball and rig paths resolved from the file's folder).
        label: its grid values, "predictor=physics distribution=amateur" ("base" without a grid).
        id: 12 hex digits, a hash of what decides its trials (`cell_id`).
    """

    options: dict[str, Any]
    config: TrialsConfig
    label: str
    id: str


def load_campaign(path: str | Path, *, zenoh_config: str = "", prefix: str = "tt") -> list[Cell]:
    """The cells of campaign file `path`, in grid order (the last grid key varies fastest).

    An unknown key, a key given twice, a value of the wrong type or out of range, an unknown
    distribution or robot, an unreadable ball or rig file: a `ConfigError` of one line naming the
    file and the key.
    """
    p = Path(path)
    data = read_mapping(p)
    for key in data:
        if key not in FILE_KEYS:
            raise ConfigError(f"{p}: unknown key {key!r}; a campaign file has {', '.join(FILE_KEYS)}")
    base, grid = _table(p, data, "base"), _table(p, data, "grid")
    shared: dict[str, Any] = {}
    for where, table in (("", {k: data[k] for k in ("n", "seed") if k in data}), ("base.", base)):
        for key, value in table.items():
            _check_key(p, where + key, key, shared, grid)
            shared[key] = _value(p, where + key, key, value)
    axes: dict[str, list[Any]] = {}
    for key, values in grid.items():
        _check_key(p, f"grid.{key}", key, shared, {})
        if not isinstance(values, list) or not values:
            raise ConfigError(f"{p}: grid.{key} = {values!r}: must be a non-empty list (each value a cell)")
        axes[key] = [_value(p, f"grid.{key}[{i}]", key, v) for i, v in enumerate(values)]
        if len(set(map(repr, axes[key]))) < len(values):
            raise ConfigError(f"{p}: grid.{key} = {values!r}: lists a value twice")
    cells = []
    for combo in itertools.product(*axes.values()):
        varied = dict(zip(axes, combo, strict=True))
        options = {**shared, **varied}
        label = " ".join(f"{k}={_show(v)}" for k, v in varied.items()) or "base"
        if options.get("balls") and "distribution" in options:
            raise ConfigError(f"{p}: cell {label}: balls and distribution exclude each other")
        resolved = {k: _resolve(p, k, v) for k, v in options.items()}
        try:
            config = TrialsConfig(**resolved, zenoh_config=zenoh_config, prefix=prefix)
        except ConfigError as exc:
            raise ConfigError(f"{p}: cell {label}: {exc}") from exc
        written = {k: v.items() if isinstance(v, Faults) else v for k, v in options.items()}  # JSON-ready
        cells.append(Cell(options=written, config=config, label=label, id=cell_id(config)))
    return cells


def _table(path: Path, data: dict[str, Any], key: str) -> dict[str, Any]:
    table = data.get(key, {})
    if not isinstance(table, dict):
        raise ConfigError(f"{path}: {key} must be a table of options ([{key}])")
    return table


def _check_key(path: Path, where: str, key: str, shared: dict[str, Any], grid: dict[str, Any]) -> None:
    """`key` is a cell option, given once in the file."""
    if key not in CELL_OPTIONS:
        raise ConfigError(f"{path}: {where}: unknown option; options: {', '.join(CELL_OPTIONS)}")
    if key in shared or key in grid:
        raise ConfigError(f"{path}: {where}: given twice (top level, [base] or [grid])")


def _value(path: Path, where: str, key: str, value: Any) -> Any:
    """Option `key`'s `value`, of its default's type (a list for a tuple), checked as `TrialsConfig`
    checks it; a distribution, robot, ball or rig file it names must exist."""
    default = _DEFAULTS[key]
    if key == "faults":  # `--fault`'s items: faults = ["frame_drop=0.1", "blind=0.1"]
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise ConfigError(f'{path}: {where} = {value!r}: must be a list like ["frame_drop=0.1"]')
        try:
            return Faults.parse(value)
        except ConfigError as exc:
            raise ConfigError(f"{path}: {where}: {exc}") from exc
    if isinstance(default, tuple):
        fits = isinstance(value, list) and (
            not default
            or (
                len(value) == len(default)
                and all(_fits(v, type(d)) for v, d in zip(value, default, strict=True))
            )
        )
        if not fits:
            raise ConfigError(f"{path}: {where} = {value!r}: must be a list like {list(default)}")
    elif type(default) in _KINDS and not _fits(value, type(default)):
        raise ConfigError(f"{path}: {where} = {value!r}: must be {_KINDS[type(default)]}")
    given = _resolve(path, key, tuple(value) if isinstance(default, tuple) else value)
    try:
        TrialsConfig(**{key: given})
        _check_exists(key, given)
    except TTBotError as exc:
        said = str(exc).removeprefix(f"TrialsConfig.{key} = {given!r}: ")  # the file says which key
        raise ConfigError(f"{path}: {where} = {value!r}: {said}") from exc
    return tuple(value) if isinstance(default, tuple) else value


def _fits(value: Any, kind: type) -> bool:
    """`value` goes where a `kind` does: an integer where a number goes, never a bool for a number."""
    if kind is bool or isinstance(value, bool):
        return kind is bool and isinstance(value, bool)
    return isinstance(value, int | float) if kind is float else isinstance(value, kind)


def _check_exists(key: str, value: Any) -> None:
    """The named distribution and robot exist; the ball and rig files read."""
    if key == "distribution":
        from sim.launcher import launch

        launch(value, 0, 0)
    elif key == "balls" and value:
        from sim.ballfile import read_balls

        read_balls(value)
    elif key == "robot":
        import robots

        robots.load(value)
    elif key == "rig" and value:
        from perception.rig import load_rig

        load_rig(value)


def _resolve(path: Path, key: str, value: Any) -> Any:
    """A ball or rig file's path, relative to the campaign file's folder unless absolute; others as given."""
    if key in FILE_OPTIONS and value and not os.path.isabs(value):
        return str(path.parent / value)
    return value


def _show(value: Any) -> str:
    if isinstance(value, Faults):
        return ",".join(value.items()) or "none"
    return ",".join(f"{v:g}" for v in value) if isinstance(value, tuple) else str(value)


def cell_id(config: TrialsConfig) -> str:
    """12 hex digits naming what decides a cell's trials: its options but `n` (trial i is the same in a
    campaign of any size, so a larger `n` extends a cell), the contents of its ball and rig files (the
    bundled default rig's when it names none), and the ball model the world flies ($TTBOT_BALL_MODEL's
    contents, or the shipped one)."""
    identity: dict[str, Any] = {k: getattr(config, k) for k in CELL_OPTIONS if k != "n"}
    identity["rig"] = config.rig_file()  # the file a rig of "" stands for: its contents decide
    for key in FILE_OPTIONS:
        if identity[key]:
            identity[key] = _digest(identity[key])
    model = os.environ.get(BALL_MODEL_ENV, "")
    identity["ball_model"] = _digest(model) if model else "shipped"
    identity["faults"] = config.faults.as_dict()
    text = json.dumps(identity, sort_keys=True, default=list)
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def _digest(path: str) -> str:
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror})") from exc
