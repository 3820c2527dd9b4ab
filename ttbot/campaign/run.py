"""Play a campaign: every cell's missing trials, kept as they come, and each cell's statistics."""

from __future__ import annotations

import dataclasses
import math
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sim.ball import Ball
from ttbot.campaign.executors import Executor, LocalExecutor, RayExecutor, exit_on_sigterm
from ttbot.campaign.grid import Cell
from ttbot.campaign.store import Kept, TrialStore, record_from_dict
from ttbot.nodes.sim_node import TrialRecord
from ttbot.trial_stats import summarize
from ttbot.trials import incoming_balls

MAX_CHUNK = 25  # trials per chunk at most: a chunk pays its set-up (world, nodes, sessions) once [-]


@dataclass
class CellResult:
    """A cell's trials, in order, and their statistics (`summarize`'s; its `config` the cell's options)."""

    cell: Cell
    records: list[TrialRecord]
    summary: dict[str, Any]


@dataclass
class CampaignResult:
    """A campaign's cells, and what this run of it played.

    Attributes:
        executor: "local" or "ray". workers: what it ran chunks on (processes, or Ray's CPUs) [-].
        trials_run: the trials this run played [-]. trials_kept: those it found kept [-].
        wall_s: from the executor's start to the last chunk's end, start-up included [s].
    """

    cells: list[CellResult]
    executor: str
    workers: int
    trials_run: int
    trials_kept: int
    wall_s: float

    @property
    def trials_per_s(self) -> float | None:
        """The campaign's throughput, every worker and all set-up included [1/s]."""
        return self.trials_run / self.wall_s if self.trials_run and self.wall_s > 0 else None

    def summary(self) -> dict[str, Any]:
        """The `--json` object: each cell's statistics, then the run's."""
        return {
            "cells": [{"id": c.cell.id, "label": c.cell.label, **c.summary} for c in self.cells],
            "trials_per_s": self.trials_per_s,
            "executor": self.executor,
            "workers": self.workers,
            "trials_run": self.trials_run,
            "trials_kept": self.trials_kept,
            "wall_s": self.wall_s,
        }


def run_campaign(
    cells: list[Cell],
    *,
    out: Path | None = None,
    executor: str = "local",
    workers: int = 0,
    address: str = "",
    max_chunk: int = MAX_CHUNK,
    progress: bool = True,
) -> CampaignResult:
    """Play the cells' missing trials, keep each as it comes, and compute every cell's statistics.

    `workers` (0: this machine's CPUs) are the local worker processes, or the CPUs of an in-process
    Ray instance (`address` empty). With `out`, the trials kept there are read and not played again,
    and every new one is written there (`TrialStore`). Chunks hold at most `max_chunk` trials, fewer
    where that gives every worker one. tqdm bars on stderr: the campaign's, and one per cell.
    """
    workers = workers or len(os.sched_getaffinity(0))
    store = TrialStore(out)
    runner: Executor | None = None
    bars: dict[str, Any] = {}
    on_main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, exit_on_sigterm) if on_main else None  # unwind, stop workers
    aborted = True
    try:
        balls = _balls(cells)
        kept = {c.id: store.load(c, balls[c.id]) for c in cells}
        missing = {
            c.id: [i for i in range(len(balls[c.id])) if i + 1 not in kept[c.id].records] for c in cells
        }
        n_missing, n_kept = sum(map(len, missing.values())), sum(len(k.records) for k in kept.values())
        _open_bars(bars, cells, balls, kept, n_missing + n_kept, n_kept, progress)
        keeper = _Keeper(cells, kept, store, bars)
        t0 = time.perf_counter()
        if n_missing:
            local = executor == "local"
            runner = LocalExecutor(min(workers, n_missing)) if local else RayExecutor(address, workers)
            size = max(1, min(max_chunk, math.ceil(n_missing / runner.parallelism)))
            _submit_chunks(runner, cells, missing, balls, size)
            while runner.pending:
                keeper.take(*runner.wait(0.2))
        wall = time.perf_counter() - t0
        aborted = False
    finally:
        if runner is not None:
            runner.close(aborted)
        store.close()
        for bar in bars.values():
            bar.close()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    return CampaignResult(
        cells=[_cell_result(c, kept[c.id]) for c in cells],
        executor=executor,
        workers=runner.parallelism if runner is not None else workers,
        trials_run=keeper.played,
        trials_kept=n_kept,
        wall_s=wall,
    )


def _open_bars(
    bars: dict[str, Any],
    cells: list[Cell],
    balls: dict[str, list[Ball]],
    kept: dict[str, Kept],
    total: int,
    n_kept: int,
    progress: bool,
) -> None:
    """Open into `bars` the tqdm bars on stderr: the campaign's ("campaign", of `total` trials), and one
    per cell (by its id) under it, each from the trials already kept."""
    from tqdm import tqdm

    bars["campaign"] = tqdm(
        total=total, initial=n_kept, desc="campaign", unit="trial", file=sys.stderr, disable=not progress,
    )  # fmt: skip
    for k, c in enumerate(cells):
        bars[c.id] = tqdm(
            total=len(balls[c.id]), initial=len(kept[c.id].records), desc=c.label, unit="trial",
            file=sys.stderr, disable=not progress, position=k + 1,
        )  # fmt: skip


def _submit_chunks(
    runner: Executor,
    cells: list[Cell],
    missing: dict[str, list[int]],
    balls: dict[str, list[Ball]],
    size: int,
) -> None:
    """Submit each cell's `missing` trials to `runner`, in chunks of `size` on one worker each, every chunk
    under its own key prefix (`<prefix>/<cell id>/<chunk>`): no cross-talk."""
    chunk_no = 0
    for c in cells:
        for start in range(0, len(missing[c.id]), size):
            prefix = f"{c.config.prefix}/{c.id}/{chunk_no}"
            config = dataclasses.replace(c.config, prefix=prefix, workers=1)
            runner.submit(config, c.id, missing[c.id][start : start + size], balls[c.id])
            chunk_no += 1


class _Keeper:
    """Keeps what the chunks send: each trial once (a retried chunk sends its trials again), in its cell's
    `kept` trials, in the store and on the bars; each finished chunk's time and message counts. `played`
    counts the trials this run played."""

    def __init__(self, cells: list[Cell], kept: dict[str, Kept], store: TrialStore, bars: dict[str, Any]):
        self.by_id = {c.id: c for c in cells}
        self.kept, self.store, self.bars = kept, store, bars
        self.played = 0

    def take(self, trials: list[tuple[str, dict[str, Any]]], chunks: list[dict[str, Any]]) -> None:
        """Keep the trials sent as they finished ((cell id, record)), then the chunks that ended."""
        for cell_id, record in trials:
            self.keep(cell_id, record)
        for chunk in chunks:
            for record in chunk["records"]:
                self.keep(chunk["cell"], record)
            cell = self.by_id[chunk["cell"]]
            entry = {
                "trials": [r["index"] for r in chunk["records"]],
                "play_s": chunk["play_s"],
                "messages": _rekey(chunk["messages"], chunk["prefix"], cell.config.prefix),
            }
            self.kept[cell.id].chunks.append(entry)
            self.store.add_chunk(cell, entry)

    def keep(self, cell_id: str, record: dict[str, Any]) -> None:
        if record["index"] not in self.kept[cell_id].records:
            self.kept[cell_id].records[record["index"]] = record_from_dict(record)
            self.store.add_trial(self.by_id[cell_id], record)
            self.played += 1
            self.bars["campaign"].update(1)
            self.bars[cell_id].update(1)


def _balls(cells: list[Cell]) -> dict[str, list[Ball]]:
    """Each cell's incoming balls, launched once for all the cells that share them (launching shoots
    every ball through the world, ~0.1 s each)."""
    launched: dict[tuple[str, str, int, int], list[Ball]] = {}
    out = {}
    for c in cells:
        key = (c.config.distribution, c.config.balls, c.config.n, c.config.seed)
        if key not in launched:
            launched[key] = incoming_balls(c.config)
        out[c.id] = launched[key]
    return out


def _rekey(messages: dict[str, Any], chunk_prefix: str, prefix: str) -> dict[str, Any]:
    """A chunk's message counts under the campaign's prefix (`tt/<cell>/3/arm/state` -> `tt/arm/state`)."""
    n = len(chunk_prefix)
    return {(prefix + k[n:] if k.startswith(chunk_prefix + "/") else k): v for k, v in messages.items()}


def _add_chunks(parts: list[dict[str, dict[str, int]]]) -> dict[str, dict[str, int]]:
    """The message counts of chunks, each its own network: what was published, received, malformed and
    lost adds up (each chunk counted its losses); subscribers are per chunk (`merge_summaries` adds the
    parts of one network, where every subscriber hears every publisher)."""
    total: dict[str, dict[str, int]] = {}
    for part in parts:
        for key, row in part.items():
            acc = total.setdefault(key, dict.fromkeys(row, 0))
            for k, v in row.items():
                acc[k] = max(acc.get(k, 0), v) if k.endswith("subscribers") else acc.get(k, 0) + v
    return dict(sorted(total.items()))


def _cell_result(cell: Cell, kept: Kept) -> CellResult:
    """The cell's statistics over all its trials; time and message counts over the chunks that ran to
    their end (a chunk cut short left its trials, not its counts): trials/s per worker, set-up excluded."""
    records = [kept.records[i] for i in sorted(kept.records)]
    play_s = sum(c["play_s"] for c in kept.chunks)
    summary = summarize(records, _add_chunks([c["messages"] for c in kept.chunks]), play_s, cell.config)
    summary["trials_per_s"] = sum(len(c["trials"]) for c in kept.chunks) / play_s if play_s > 0 else None
    summary["config"] = cell.options
    return CellResult(cell=cell, records=records, summary=summary)
