"""The trials a campaign keeps: trial records as plain JSON, one file of JSON lines per cell.

`record_to_dict` / `record_from_dict` turn a `TrialRecord` (a dataclass holding a `sim.ball.Ball` of
numpy arrays) into plain JSON values and back, exactly (floats round-trip through JSON), so that a
record crosses a process or a Ray task and lies on disk as the same record.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from sim.ball import Ball
from sim.referee import EventKind, Outcome
from ttbot.campaign.grid import Cell
from ttbot.errors import InputError
from ttbot.nodes.sim_node import RealtimeCounts, TrialRecord


def record_to_dict(record: TrialRecord) -> dict[str, Any]:
    """A trial record as plain JSON values (arrays and tuples as lists); `record_from_dict` inverts it."""
    return _plain(dataclasses.asdict(record))


def _plain(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple | np.ndarray):
        return [_plain(v) for v in value]
    return value.item() if isinstance(value, np.generic) else value


def record_from_dict(data: dict[str, Any]) -> TrialRecord:
    """The trial record `record_to_dict` wrote."""
    d = dict(data)
    d["ball"] = Ball(**d["ball"])
    d["realtime"] = RealtimeCounts(**d["realtime"]) if d.get("realtime") is not None else None
    d["target"] = tuple(d["target"])
    d["outcome"] = Outcome(d["outcome"])
    d["events"] = [(t, EventKind(kind), tuple(pos)) for t, kind, pos in d["events"]]
    d["prediction_errors"] = [tuple(e) for e in d["prediction_errors"]]
    for key in ("landing", "planned_hit"):
        d[key] = tuple(d[key]) if d[key] is not None else None
    return TrialRecord(**d)


@dataclass
class Kept:
    """What a cell's file holds: its trials by index (1-based, as `TrialRecord.index`) and its chunks
    that ran to their end ({"trials": indices, "play_s": [s], "messages": counts})."""

    records: dict[int, TrialRecord] = field(default_factory=dict)
    chunks: list[dict[str, Any]] = field(default_factory=list)


class TrialStore:
    """The trials a campaign keeps in `folder`/trials/<cell id>.jsonl, one JSON object a line.

    A cell's file opens with `{"cell": {"label": ..., "options": ...}}`, then holds `{"trial": record}`
    for every trial, written and flushed the moment it reaches the driver, and `{"chunk": ...}` for
    every chunk that ran to its end. A last line cut short by an interruption is dropped when the file
    is read. Without a folder nothing is written. One campaign at a time writes a folder (a lock).
    """

    def __init__(self, folder: Path | None) -> None:
        self.folder = folder / "trials" if folder is not None else None
        self._files: dict[str, IO[str]] = {}
        self._lock: IO[str] | None = None
        if self.folder is not None:
            import fcntl

            self.folder.mkdir(parents=True, exist_ok=True)
            self._lock = (self.folder / ".lock").open("w")
            try:
                fcntl.flock(self._lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                self._lock.close()
                raise InputError(f"--out {folder}: another campaign is writing there") from None

    def load(self, cell: Cell, balls: list[Ball]) -> Kept:
        """The cell's kept trials and chunks; each trial's ball must be the cell's ball of that index."""
        kept = Kept()
        if self.folder is None:
            return kept
        path = self.folder / f"{cell.id}.jsonl"
        if path.exists():
            text = path.read_text()
            lines = text.split("\n")
            if lines[-1]:  # the last line was cut short: drop it, so that the next line starts afresh
                path.write_text(text[: len(text) - len(lines[-1])])
            for number, line in enumerate(lines[:-1], 1):
                try:
                    entry = json.loads(line)
                    if "trial" in entry:
                        record = record_from_dict(entry["trial"])
                        kept.records[record.index] = record
                    elif "chunk" in entry:
                        kept.chunks.append(entry["chunk"])
                except (ValueError, KeyError, TypeError) as exc:
                    raise InputError(f"{path}:line {number}: not a campaign line ({exc})") from exc
            for index, record in kept.records.items():
                if index > len(balls) or not _same_ball(record.ball, balls[index - 1]):
                    raise InputError(
                        f"{path}: trial {index}'s ball is not the cell's ball {index}: "
                        "its balls changed; write to a new --out"
                    )
        self._files[cell.id] = path.open("a")
        if not path.stat().st_size:
            self._write(cell.id, {"cell": {"label": cell.label, "options": cell.options}})
        return kept

    def add_trial(self, cell: Cell, record: dict[str, Any]) -> None:
        self._write(cell.id, {"trial": record})

    def add_chunk(self, cell: Cell, chunk: dict[str, Any]) -> None:
        self._write(cell.id, {"chunk": chunk})

    def _write(self, cell_id: str, entry: dict[str, Any]) -> None:
        if cell_id in self._files:
            f = self._files[cell_id]
            f.write(json.dumps(entry) + "\n")
            f.flush()

    def close(self) -> None:
        for f in self._files.values():
            f.close()
        if self._lock is not None:
            self._lock.close()


def _same_ball(a: Ball, b: Ball) -> bool:
    return all(np.array_equal(getattr(a, k), getattr(b, k)) for k in ("pos", "vel", "spin"))
