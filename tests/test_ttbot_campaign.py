"""Campaigns: the file, the kept trials, and a grid of cells played by local workers or Ray.

A campaign file fails in one line naming the file and the key; a trial record round-trips exactly
through JSON; the same seeds give the same outcomes on local workers and on Ray; a campaign started
again on its folder plays only the missing trials and ends as a full run ends; an in-process Ray
instance listens on loopback only.
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import ipaddress
import json
import os
from pathlib import Path

import numpy as np
import pytest

from sim.ball import Ball
from sim.referee import EventKind, Outcome
from ttbot.campaign import (
    TrialStore,
    cell_id,
    load_campaign,
    record_from_dict,
    record_to_dict,
    run_campaign,
)
from ttbot.cli import main
from ttbot.commands.campaign import write_table
from ttbot.errors import InputError
from ttbot.nodes.sim_node import RealtimeCounts, TrialRecord

ROOT = Path(__file__).parents[1]
SMALL = """n = 2
seed = 5
[base]
camera_mode = "projected"
[grid]
predictor = ["physics", "hybrid"]
"""


def write(folder: Path, text: str, name: str = "campaign.toml") -> Path:
    path = folder / name
    path.write_text(text)
    return path


def test_the_shipped_campaign_is_a_four_cell_grid():
    """configs/campaign.toml: 2 predictors x 2 distributions, 100 projected balls each, distinct ids."""
    cells = load_campaign(ROOT / "configs" / "campaign.toml")
    assert [c.label for c in cells] == [
        "predictor=physics distribution=amateur",
        "predictor=physics distribution=topspin",
        "predictor=hybrid distribution=amateur",
        "predictor=hybrid distribution=topspin",
    ]
    assert all(
        c.config.n == 100 and c.config.seed == 3 and c.config.camera_mode == "projected" for c in cells
    )
    assert len({c.id for c in cells}) == 4


@pytest.mark.parametrize(
    ("text", "where"),
    [
        ("n = 2\nballs_per_cell = 3\n", "'balls_per_cell'"),
        ("[base]\ncamera = 'projected'\n", "base.camera"),
        ("[base]\ncamera_mode = 'fancy'\n", "base.camera_mode"),
        ("n = 'ten'\n", "n = 'ten'"),
        ("n = 0\n", "n = 0"),
        ("[grid]\npredictor = 'physics'\n", "grid.predictor"),
        ("[grid]\npredictor = []\n", "grid.predictor"),
        ("[grid]\npredictor = ['physics', 'physics']\n", "grid.predictor"),
        ("[grid]\ndistribution = ['amateur', 'fast']\n", "grid.distribution[1]"),
        ("[base]\nrobot = 'r2d2'\n", "base.robot"),
        ("[base]\nrig = 'missing.yaml'\n", "base.rig"),
        ("[base]\ntarget = [-0.5, 0.0]\n", "base.target"),
        ("[base]\ntarget = 0.9\n", "base.target"),
        ("[base]\nrealtime = 1\n", "base.realtime"),
        ("seed = 1\n[grid]\nseed = [1, 2]\n", "seed: given twice"),
        ("[base]\nworkers = 2\n", "base.workers"),
        ("[base]\nballs = 'b.jsonl'\n[grid]\ndistribution = ['amateur']\n", "balls and distribution"),
        ("n = [\n", "not valid TOML"),
        ("[base]\nfaults = 'frame_drop=0.1'\n", "base.faults"),
        ("[grid]\nfaults = [['frame_drop=2']]\n", "grid.faults[0]"),
    ],
)
def test_a_bad_campaign_file_is_one_line_naming_file_and_key(tmp_path, capsys, text, where):
    """Unknown keys, bad values, unknown names, missing files: exit 2, one stderr line with the file and
    the key, nothing on stdout, no trial played."""
    (tmp_path / "b.jsonl").write_text('{"pos": [1.5, 0, 0.3], "vel": [-5, 0, 1], "spin": [0, 0, 0]}\n')
    path = write(tmp_path, text)
    assert main(["campaign", str(path)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.count("\n") == 1 and str(path) in captured.err and where in captured.err


def test_faults_are_a_grid_axis_like_any_option(tmp_path):
    """`faults` takes `--fault`'s items; each set of faults is its own cell, with its own id."""
    cells = load_campaign(write(tmp_path, "n = 2\n[grid]\nfaults = [[], ['frame_drop=0.1', 'blind=0.2']]\n"))
    assert [c.config.faults.as_dict()["frame_drop"] for c in cells] == [0.0, 0.1]
    assert cells[1].config.faults.blind_s == 0.2 and cells[1].label == "faults=frame_drop=0.1,blind=0.2"
    assert cells[0].label == "faults=none" and cells[0].id != cells[1].id


def test_cell_ids_name_what_decides_the_trials(tmp_path):
    """A cell's id is the same for any n (a larger n extends the cell), differs with any option, and
    with the contents of its ball file."""
    balls = tmp_path / "b.jsonl"
    balls.write_text('{"pos": [1.5, 0, 0.3], "vel": [-5, 0, 1], "spin": [0, 0, 0]}\n')
    ids = {}
    for name, text in {
        "n2": "n = 2\n[base]\nballs = 'b.jsonl'\n",
        "n9": "n = 9\n[base]\nballs = 'b.jsonl'\n",
        "seed": "n = 2\nseed = 1\n[base]\nballs = 'b.jsonl'\n",
    }.items():
        (cell,) = load_campaign(write(tmp_path, text, f"{name}.toml"))
        ids[name] = cell.id
    assert ids["n2"] == ids["n9"] != ids["seed"]
    before = cell_id(cell.config)
    balls.write_text('{"pos": [1.5, 0, 0.3], "vel": [-6, 0, 1], "spin": [0, 0, 0]}\n')
    assert cell_id(cell.config) != before


def sample_record() -> TrialRecord:
    return TrialRecord(
        index=3,
        ball=Ball(pos=[1.5, 0.1, 0.3], vel=[-5.0, 0.2, 1.0], spin=[0.0, -150.0, 0.0], target=[0.9, 0.1]),
        target=(0.9, 0.1),
        outcome=Outcome.RETURNED,
        events=[
            (0.1 + 0.2, EventKind.BOUNCE_ROBOT, (-0.5, 0.1, 0.02)),
            (0.71, EventKind.RACKET, (-1.5, 0.1, 0.3)),
        ],
        hit_time=0.71,
        landing=(0.8, 1 / 3),
        planned_hit=(-1.5, 0.1, 0.3),
        plan_status="ok",
        commands=3,
        frames=200,
        observations=180,
        prediction_error_at_hit_mm=np.float64(5.5),
        prediction_errors=[(0.3, 20.0)],
        plan_ms=[0.2, 0.25],
        obs_to_command_ms=[5.0],
        realtime=RealtimeCounts(late_ms=[1.0], steps=10),
    )


def test_a_trial_record_round_trips_exactly_through_json():
    """record_from_dict(record_to_dict(r)) through JSON is r again: same floats, tuples, ball, counts."""
    record = sample_record()
    back = record_from_dict(json.loads(json.dumps(record_to_dict(record))))
    assert record_to_dict(back) == record_to_dict(record)
    assert back.target == record.target and back.events == record.events and back.landing == record.landing
    # the outcome and the event kinds come back as the enums, not as their names
    assert back.outcome is Outcome.RETURNED
    assert [k for _, k, _ in back.events] == [EventKind.BOUNCE_ROBOT, EventKind.RACKET]
    assert all(type(k) is EventKind for _, k, _ in back.events)
    np.testing.assert_array_equal(back.ball.spin, record.ball.spin)
    assert back.realtime == record.realtime and back.landing_error_m == record.landing_error_m


def test_the_store_drops_a_torn_last_line_and_refuses_another_cells_balls(tmp_path):
    """A line cut short by an interruption is dropped (the next line starts afresh); a kept trial whose
    ball is not the cell's is an error naming the file."""
    (tmp_path / "b.jsonl").write_text('{"pos": [1.5, 0, 0.3], "vel": [-5, 0, 1], "spin": [0, 0, 0]}\n')
    (cell,) = load_campaign(write(tmp_path, "n = 1\n[base]\nballs = 'b.jsonl'\n"))
    record = sample_record()
    path = tmp_path / "out" / "trials" / f"{cell.id}.jsonl"
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps({"trial": record_to_dict(record)}) + "\n" + '{"trial": {"ind')
    store = TrialStore(tmp_path / "out")
    with pytest.raises(InputError, match=f"{path}: trial 3's ball is not the cell's ball 3"):
        store.load(cell, [record.ball, record.ball, Ball(pos=[1, 0, 0], vel=[-5, 0, 1], spin=[0, 0, 0])])
    store.close()
    assert path.read_text().endswith("}\n")  # the torn line is gone
    store = TrialStore(tmp_path / "out")
    kept = store.load(cell, [record.ball] * 3)
    store.close()
    assert list(kept.records) == [3]


def signature(folder: Path) -> dict[str, list[tuple]]:
    """What must be identical between runs of the same seeds, per cell: each trial's outcome, events."""
    out = {}
    for path in sorted((folder / "trials").glob("*.jsonl")):
        trials = [json.loads(line)["trial"] for line in path.read_text().splitlines() if '"trial"' in line]
        out[path.stem] = sorted(
            (t["index"], t["outcome"], [(round(e[0], 6), e[1]) for e in t["events"]], t["commands"])
            for t in trials
        )
    return out


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    """`ttbot campaign FILE --out DIR --json` on two local workers: 2 cells x 2 projected balls."""
    folder = tmp_path_factory.mktemp("campaign")
    path = write(folder, SMALL)
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout):
        assert main(["campaign", str(path), "--out", str(folder / "out"), "--json", "--workers", "2"]) == 0
    return path, folder / "out", json.loads(stdout.getvalue().splitlines()[-1])


def test_the_campaign_command_writes_its_table_plot_and_trials(local_run):
    """The last line is the JSON table (per cell: config, counts, rates, outcomes); --out holds the CSV,
    the JSON, the plot and one file of trials per cell; every trial is played, no message lost."""
    _, out, summary = local_run
    assert summary["executor"] == "local" and summary["trials_run"] == 4 and summary["trials_per_s"] > 0
    assert [c["config"] for c in summary["cells"]] == [
        {"n": 2, "seed": 5, "camera_mode": "projected", "predictor": p} for p in ("physics", "hybrid")
    ]
    for c in summary["cells"]:
        assert c["n"] == 2 and sum(c["outcomes"].values()) == 2 and c["messages"]["lost"] == 0
        assert {"counted", "hit_rate", "return_rate", "hit_rate_ci95", "obs_to_command_ms_p99"} <= set(c)
    assert {p.name for p in out.iterdir()} == {"campaign.csv", "campaign.json", "campaign.png", "trials"}
    assert len((out / "campaign.csv").read_text().splitlines()) == 3
    assert len(signature(out)) == 2 and all(len(s) == 2 for s in signature(out).values())


def test_a_campaign_started_again_plays_only_the_missing_trials(local_run, tmp_path):
    """The first cell's file holds one trial (and a line cut short): the campaign plays the other three
    (one a chunk), keeps that one as it was, and ends with the full run's trials; no message is lost."""
    path, full, _ = local_run
    cells = load_campaign(path)
    first = full / "trials" / f"{cells[0].id}.jsonl"
    lines = first.read_text().splitlines()
    header, trial = lines[0], next(line for line in lines if line.startswith('{"trial": {"index": 1,'))
    (tmp_path / "trials").mkdir()
    (tmp_path / "trials" / first.name).write_text(f"{header}\n{trial}\n" + '{"trial": {"index": 2, "ba')
    result = run_campaign(cells, out=tmp_path, workers=2, max_chunk=1, progress=False)
    assert result.trials_run == 3 and result.trials_kept == 1
    assert all(c.summary["messages"]["lost"] == 0 for c in result.cells)
    assert signature(tmp_path) == signature(full)
    lines = (tmp_path / "trials" / first.name).read_text().splitlines()
    assert [line for line in lines if line.startswith('{"trial": {"index": 1,')] == [
        trial
    ]  # not played again: its timings are the first run's
    assert [c.summary["outcomes"] for c in result.cells] == [
        json.loads((full / "campaign.json").read_text())["cells"][k]["outcomes"] for k in range(2)
    ]


def test_a_fault_campaign_writes_its_cells_and_plays_its_faults(tmp_path):
    """Faults as the grid's axis with an output folder: each cell's file names its faults as `--fault`
    items (a restart's node by name), and each cell injected its own."""
    path = write(
        tmp_path,
        "n = 1\nseed = 4\n[base]\ncamera_mode = 'projected'\n"
        "[grid]\nfaults = [['loss=0.1'], ['restart=predictor']]\n",
    )
    result = run_campaign(load_campaign(path), out=tmp_path / "out", workers=1, progress=False)
    heads = [
        json.loads(f.read_text().splitlines()[0])
        for f in sorted((tmp_path / "out" / "trials").glob("*.jsonl"))
    ]
    assert sorted(h["cell"]["options"]["faults"] for h in heads) == [["loss=0.1"], ["restart=predictor"]]
    write_table(result.summary(), tmp_path / "table")  # what `ttbot campaign --out` writes
    cells = json.loads((tmp_path / "table" / "campaign.json").read_text())["cells"]
    assert [c["config"]["faults"] for c in cells] == [["loss=0.1"], ["restart=predictor"]]
    injected = {c.cell.label: c.summary["faults"]["injected"] for c in result.cells}
    assert (
        injected["faults=loss=0.1"]["frames_lost"] > 0
        and injected["faults=restart=predictor"]["restarts"] == 1
    )


def _descendants() -> set[int]:
    children: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        with contextlib.suppress(OSError):
            pid, rest = stat.read_text().split(" (", 1)
            children.setdefault(int(rest.rsplit(") ", 1)[1].split()[1]), []).append(int(pid))
    out, todo = set(), [os.getpid()]
    while todo:
        pid = todo.pop()
        out.add(pid)
        todo += children.get(pid, [])
    return out


def bound_addresses(pids: set[int]) -> set[str]:
    """The local addresses of the TCP sockets listening and the UDP sockets bound in processes `pids`."""
    inodes = set()
    for pid in pids:
        with contextlib.suppress(OSError):
            for fd in Path(f"/proc/{pid}/fd").iterdir():
                with contextlib.suppress(OSError):
                    link = os.readlink(fd)
                    if link.startswith("socket:["):
                        inodes.add(link[8:-1])
    out = set()
    for proto in ("tcp", "tcp6", "udp", "udp6"):
        for line in Path(f"/proc/net/{proto}").read_text().splitlines()[1:]:
            fields = line.split()
            if fields[9] in inodes and (fields[3] == "0A" or proto.startswith("udp")):
                raw, port = fields[1].split(":")
                words = bytes.fromhex(raw)
                packed = b"".join(words[i : i + 4][::-1] for i in range(0, len(words), 4))
                out.add(f"{ipaddress.ip_address(packed)}:{int(port, 16)}")
    return out


def is_loopback(address: str) -> bool:
    ip = ipaddress.ip_address(address.rsplit(":", 1)[0])
    mapped = getattr(ip, "ipv4_mapped", None)
    return ip.is_loopback or (mapped is not None and mapped.is_loopback)


def test_ray_plays_the_local_executors_trials_listening_on_loopback_only(local_run, tmp_path):
    """On a Ray instance started in this process (2 CPUs) the chunks become Ray tasks and give exactly
    the local workers' trials; every socket Ray's processes listen on is on 127.0.0.1."""
    if importlib.util.find_spec("ray") is None:  # not imported: ttbot must import it (loopback only)
        pytest.skip("Ray is not installed (pip install 'ttbot[campaign]')")
    from ttbot.campaign.executors import RayExecutor

    path, full, _ = local_run
    ray = RayExecutor("", 2)  # the campaign below runs on this instance and leaves it running
    try:
        result = run_campaign(load_campaign(path), out=tmp_path, executor="ray", progress=False)
        addresses = bound_addresses(_descendants())  # Ray's servers and its workers, still up
    finally:
        ray.close(abort=False)
    assert addresses and all(is_loopback(a) for a in addresses), addresses
    assert result.executor == "ray" and result.trials_run == 4
    assert signature(tmp_path) == signature(full)


def test_a_cell_without_a_rig_is_the_cell_of_the_bundled_rig_it_plays():
    """A cell naming no rig plays the trials' default rig (full_table): it is that rig's cell, and not
    the cell of the robot's pair alone, so a stored result of the one is never taken for the other."""
    from perception.rig import bundled_rig_path
    from ttbot.campaign.grid import cell_id
    from ttbot.trials import TrialsConfig

    default = cell_id(TrialsConfig())
    assert default == cell_id(TrialsConfig(rig=str(bundled_rig_path("full_table"))))
    assert default != cell_id(TrialsConfig(rig=str(bundled_rig_path("default"))))
