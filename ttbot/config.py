"""One config mechanism: frozen, keyword-only dataclasses that validate themselves.

A config class is a `@dataclass(frozen=True, kw_only=True)` whose fields carry
physical defaults (units in the field's comment or docstring) and whose
`__post_init__` calls `check(...)` helpers that raise `ConfigError` naming the
field and what is allowed. `load(cls, path)` builds one from a TOML or YAML
file (the only place configs are read from files); unknown keys are errors.

This module imports nothing from the project; the domain packages may use it.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import yaml

from ttbot.errors import ConfigError

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

T = TypeVar("T")


def check(condition: bool, cls: DataclassInstance | str, field: str, allowed: str, value: object) -> None:
    """Raise `ConfigError` unless `condition`; the message names class, field, allowed range and value."""
    if not condition:
        name = cls if isinstance(cls, str) else type(cls).__name__
        raise ConfigError(f"{name}.{field} = {value!r}: must be {allowed}")


def check_positive(obj: DataclassInstance, *fields: str) -> None:
    """Each named float field is finite and > 0."""
    for f in fields:
        v = getattr(obj, f)
        check(isinstance(v, int | float) and math.isfinite(v) and v > 0, obj, f, "a finite number > 0", v)


def check_range(obj: DataclassInstance, field: str, lo: float, hi: float) -> None:
    """The named field lies in [lo, hi]."""
    v = getattr(obj, field)
    check(isinstance(v, int | float) and lo <= v <= hi, obj, field, f"in [{lo}, {hi}]", v)


def read_mapping(path: str | Path) -> dict[str, Any]:
    """Read a TOML (.toml) or YAML (.yaml/.yml) file into a dict; errors name the file."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read config file ({exc.strerror})") from exc
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{p}: not a UTF-8 text file") from exc
    try:
        if p.suffix == ".toml":
            data = tomllib.loads(text)
        elif p.suffix in (".yaml", ".yml"):
            data = yaml.safe_load(text)
        else:
            raise ConfigError(f"{p}: config files are .toml, .yaml or .yml")
    except (tomllib.TOMLDecodeError, yaml.YAMLError) as exc:
        raise ConfigError(f"{p}: not valid {p.suffix[1:].upper()}: {exc}") from exc
    if not isinstance(data, dict):
        raise ConfigError(f"{p}: the top level must be a mapping of field names to values")
    return data


def from_mapping(cls: type[T], data: dict[str, Any], where: str = "") -> T:
    """Build config class `cls` from a dict; nested dataclass fields recurse; unknown keys are errors."""
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"{where or cls.__name__}: unknown keys {unknown}; known: {sorted(fields)}")
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        ftype = fields[key].type
        sub = _dataclass_type(cls, ftype)
        if sub is not None and isinstance(value, dict):
            value = from_mapping(sub, value, f"{where or cls.__name__}.{key}")
        elif isinstance(value, list):
            value = tuple(value)
        kwargs[key] = value
    try:
        return cls(**kwargs)
    except TypeError as exc:
        raise ConfigError(f"{where or cls.__name__}: {exc}") from exc


def load(cls: type[T], path: str | Path) -> T:
    """Build config class `cls` from a TOML or YAML file."""
    return from_mapping(cls, read_mapping(path), where=str(path))


def _dataclass_type(owner: type, annotation: Any) -> type | None:
    if isinstance(annotation, str):
        import sys

        module = sys.modules[owner.__module__]
        annotation = getattr(module, annotation, None)
    return annotation if isinstance(annotation, type) and dataclasses.is_dataclass(annotation) else None
