"""Campaigns: a grid of trial configurations, N balls each, played by local worker processes or Ray.

A campaign file (TOML or YAML; `grid`) gives the balls per cell (`n`), the seed, the options every
cell shares (`[base]`) and the options to vary (`[grid]`, every combination a cell); the keys are
`ttbot trials`' options with `_` for `-`::

    n = 20
    seed = 3
    [base]
    camera_mode = "projected"
    [grid]
    predictor = ["physics", "hybrid"]
    distribution = ["amateur", "topspin"]

A cell's trials are cut into chunks, each played by `ttbot.trials.run_chunk` under its own key prefix
on a local worker process or as a Ray task (`executors`). Trial i of a cell draws its randomness
from `trial_seed(seed, i)` alone, so its outcome is the same whichever executor, worker or chunk
plays it. Given a folder, every finished trial is appended to `trials/<cell id>.jsonl` the moment it
reaches the driver (`store`); the cell id is a hash of what decides the cell's trials. A campaign
interrupted (Ctrl-C, a lost worker, a killed node) and started again on the same folder plays only
the trials that are missing (`run`).
"""

from ttbot.campaign.grid import CELL_OPTIONS, Cell, cell_id, load_campaign
from ttbot.campaign.run import MAX_CHUNK, CampaignResult, CellResult, run_campaign
from ttbot.campaign.store import TrialStore, record_from_dict, record_to_dict

__all__ = [
    "CELL_OPTIONS",
    "MAX_CHUNK",
    "CampaignResult",
    "Cell",
    "CellResult",
    "TrialStore",
    "cell_id",
    "load_campaign",
    "record_from_dict",
    "record_to_dict",
    "run_campaign",
]
