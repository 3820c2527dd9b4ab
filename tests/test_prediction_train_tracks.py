"""`ttbot train --tracks`: short runs on synthesised tracks (no ../shared/data, no MuJoCo)."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys

import numpy as np
import pytest
import torch
from test_prediction_real_flights import synthetic_tracks, write_tracks

from prediction import identify, lstm
from ttbot.cli import main

N_TRACKS = 12


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A 30-step real-only run on 12 synthetic tracks; (tracks file, weights, card, printed JSON)."""
    d = tmp_path_factory.mktemp("train_tracks")
    path = d / "tracks.jsonl"
    write_tracks(path, synthetic_tracks(N_TRACKS))
    out = d / "w.pt"
    args = [
        "train",
        "--tracks",
        str(path),
        "--prior",
        "none",
        "--steps",
        "30",
        "--n-val",
        "2",
        "--out",
        str(out),
    ]
    assert main(args) == 0
    return path, out, json.loads(out.with_suffix(".json").read_text())


def test_weights_load_and_the_card_holds_the_validation_figures(trained, capsys):
    """The weights load weights_only; the card holds physics vs hybrid on the validation split per lead
    and phase, the data's hash, the split and the ship check."""
    path, out, card = trained
    lstm.DualLSTM().load_state_dict(torch.load(out, weights_only=True))
    assert card["command"].startswith("ttbot train --tracks tracks.jsonl --out w.pt --prior none --steps 30")
    tracks = card["data"]["tracks"]
    assert tracks["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
    assert tracks["tracks_train"] + tracks["tracks_val"] == N_TRACKS
    assert tracks["train_examples"] > 0 and tracks["val_examples"] > 0
    val = card["val_tracks_error_mm"]
    assert val["n"] == tracks["tracks_val"]
    for mode in ("physics", "hybrid"):
        assert all(isinstance(val[mode][k], float) for k in ("100", "200", "300"))
        for phase in ("before_bounce", "across_bounce", "after_bounce"):
            assert set(val["phases"][phase][mode]) == {"100", "200", "300"}
    ship = card["ship"]
    assert isinstance(ship["hybrid_beats_physics"], bool)
    beats = all(val["hybrid"][k] < val["physics"][k] for k in ("100", "200", "300"))
    assert ship["hybrid_beats_physics"] == beats
    assert card["metrics"]["flight"]["examples"] > 0 and card["metrics"]["bounce"]["examples"] > 0
    # the simulated check (what the networks do in the simulated world) and its seeds
    assert set(card["val_median_error_mm"]) == {"physics", "lstm", "hybrid"}
    assert card["data"]["train_seed"] is None and card["data"]["val_seed"] == 200_000


def test_the_validation_tracks_are_the_identify_split(trained):
    """The card's validation lines are exactly those `prediction.identify.split` holds out."""
    _, _, card = trained
    mask = identify.split([f"line {n}" for n in range(1, N_TRACKS + 1)])
    assert card["data"]["tracks"]["val_lines"] == [int(n) for n in np.flatnonzero(mask) + 1]
    assert card["data"]["tracks"]["tracks_val"] == int(mask.sum()) > 0


def test_fine_tuning_from_given_weights(trained, tmp_path, capsys):
    """`--prior finetune --init W` starts from W (its card recorded), keeps W's ablation network and
    early-stops on the validation tracks (never worse there than where it started)."""
    path, first, _ = trained
    out = tmp_path / "ft.pt"
    args = ["train", "--tracks", str(path), "--prior", "finetune", "--init", str(first), "--steps", "20"]
    assert main([*args, "--n-val", "2", "--out", str(out)]) == 0
    card = json.loads(out.with_suffix(".json").read_text())
    assert card["data"]["prior"]["init"] == "w.pt" and card["data"]["prior"]["card"]["file"] == "w.pt"
    assert card["metrics"]["pure"] == {"trained": False}
    a, b = torch.load(first, weights_only=True), torch.load(out, weights_only=True)
    assert torch.equal(a["pure.head.weight"], b["pure.head.weight"])
    for net in ("flight", "bounce"):
        m = card["metrics"][net]
        assert m["val_metric_best"] <= m["val_metric_initial"] and -1 <= m["best_step"] <= 20
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["out"] == str(out)


def test_training_only_the_bounce_network_keeps_the_flight_network(trained, tmp_path, capsys):
    """`--networks bounce --init W` keeps W's flight and ablation networks bit for bit, trains a new
    bounce network behind them (early-stopped: never worse on the validation tracks than none), and
    the card's command names it; twice the same command gives the same weights."""
    path, first, _ = trained
    outs = [tmp_path / f"b{i}.pt" for i in range(2)]
    for out in outs:
        args = ["train", "--tracks", str(path), "--prior", "none", "--networks", "bounce"]
        args += ["--init", str(first)]
        assert main([*args, "--steps", "20", "--n-val", "2", "--out", str(out)]) == 0
    card = json.loads(outs[0].with_suffix(".json").read_text())
    assert "--init w.pt --networks bounce" in card["command"]
    assert card["metrics"]["flight"] == {"trained": False} and card["metrics"]["pure"] == {"trained": False}
    m = card["metrics"]["bounce"]
    assert m["val_metric_best"] <= m["val_metric_initial"] and -1 <= m["best_step"] <= 20
    a, b, c = (torch.load(f, weights_only=True) for f in (first, *outs))
    assert all(torch.equal(a[k], b[k]) for k in a if k.startswith(("flight.", "pure.")))
    assert all(torch.equal(b[k], c[k]) for k in b)
    # a new bounce network: its input scaling is its own training set's (the same data here, so equal),
    # its weights are not the first run's
    assert not all(torch.equal(a[k], b[k]) for k in a if k.startswith("bounce.") and "lstm" in k)


def test_bad_options_are_errors(trained, tmp_path, capsys):
    path, first, _ = trained
    base = ["train", "--tracks", str(path), "--out", str(tmp_path / "x.pt"), "--steps", "5"]
    assert main([*base, "--prior", "none", "--init", str(first)]) == 2
    assert main([*base, "--prior", "mixed", "--real-share", "0"]) == 2
    assert main([*base, "--prior", "none", "--networks", "bounce"]) == 2
    err = capsys.readouterr().err
    assert "--init" in err and "--networks bounce" in err


def test_the_same_command_gives_the_same_weights(trained, tmp_path, capsys):
    """Training is deterministic in --seed: a card's command reproduces its weights bit for bit, run
    again in a new process (whose torch starts from another random seed) as in this one."""
    path, _, _ = trained
    outs = [tmp_path / f"r{i}.pt" for i in range(3)]
    args = ["train", "--tracks", str(path), "--prior", "none", "--steps", "10", "--n-val", "2"]
    for out in outs[:2]:
        p = subprocess.run(
            [sys.executable, "-m", "ttbot.cli", *args, "--out", str(out)], capture_output=True, text=True
        )
        assert p.returncode == 0, p.stderr
    assert main([*args, "--out", str(outs[2])]) == 0
    a, b, c = (torch.load(o, weights_only=True) for o in outs)
    assert all(torch.equal(a[k], b[k]) and torch.equal(a[k], c[k]) for k in a)
