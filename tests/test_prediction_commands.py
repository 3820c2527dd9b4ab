"""Tests of the prediction family's commands: rollout, train, eval-prediction, bench predict."""

from __future__ import annotations

import json

import torch

from prediction import lstm
from ttbot.cli import main
from ttbot.commands.prediction import MAX_HORIZON_S


def test_rollout_prints_one_json_line_per_ball(tmp_path, capsys):
    """`ttbot rollout --json` prints one object per ball, in order: a bounce or a reason."""
    f = tmp_path / "balls.jsonl"
    f.write_text(
        '{"pos": [1.5, 0.0, 0.3], "vel": [-5.0, 0.0, 1.0], "spin": [0, -50, 0]}\n'
        '{"pos": [1.5, 0.0, 0.3], "vel": [-9.0, 4.0, 1.0], "spin": [0, 0, 0]}\n'
    )
    assert main(["rollout", "--balls", str(f), "--json"]) == 0
    out = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert len(out) == 2
    assert out[0]["bounce_t"] > 0 and len(out[0]["bounce_pos"]) == 3
    assert out[1]["bounce_t"] is None and "floor" in out[1]["reason"]


def test_rollout_rejects_a_bad_ball_file_with_a_one_line_error(tmp_path, capsys):
    """A malformed ball file exits 2 with a one-line message naming the file and line."""
    f = tmp_path / "bad.jsonl"
    f.write_text('{"pos": [1, 2], "vel": [0, 0, 0], "spin": [0, 0, 0]}\n')
    assert main(["rollout", "--balls", str(f), "--json"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "bad.jsonl" in err


def test_eval_prediction_json_contract(capsys):
    """`ttbot eval-prediction --json` prints {"n", "physics", "lstm", "hybrid"}, medians at 100/200/300 ms."""
    assert main(["eval-prediction", "--n", "4", "--seed", "3", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["n"] == 4
    for mode in ("physics", "lstm", "hybrid"):
        assert set(res[mode]) == {"100", "200", "300"}
        assert all(isinstance(v, float) for v in res[mode].values())


def test_train_writes_loadable_weights_and_a_card(tmp_path, capsys):
    """A tiny `ttbot train` run writes a weights_only-loadable state dict and a card that reproduces it."""
    out = tmp_path / "w.pt"
    args = [
        "train",
        "--out",
        str(out),
        "--steps",
        "20",
        "--n-train",
        "4",
        "--n-val",
        "2",
        "--cache",
        str(tmp_path),
    ]
    assert main(args) == 0
    capsys.readouterr()
    state = torch.load(out, weights_only=True)
    model = lstm.DualLSTM()
    model.load_state_dict(state)
    card = json.loads(out.with_suffix(".json").read_text())
    assert card["command"].startswith("ttbot train --out w.pt --steps 20 --seed 0")
    assert card["data"]["train_seed"] == 100_000 and card["data"]["val_seed"] == 200_000
    assert card["metrics"]["flight"]["examples"] > 0


def test_bench_predict_prints_latency_percentiles(capsys):
    """`ttbot bench predict` prints p50 and p99 per mode."""
    assert main(["bench", "predict", "--flights", "1"]) == 0
    out = capsys.readouterr().out
    for mode in ("physics", "lstm", "hybrid"):
        assert mode in out
    assert out.count("p99") == 3


def test_rollout_horizon_is_bounded(tmp_path, capsys):
    """A horizon past MAX_HORIZON_S (1e300 s ran out of memory or hung) exits 2 naming the bound."""
    f = tmp_path / "balls.jsonl"
    f.write_text('{"pos": [1.5, 0.0, 0.3], "vel": [-7.0, 0.0, 1.0], "spin": [0, 0, 0]}\n')
    for horizon in ("1e300", "inf", "nan", "0"):
        assert main(["rollout", "--balls", str(f), "--horizon", horizon]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"(0, {MAX_HORIZON_S:g}] s" in err
    assert main(["rollout", "--balls", str(f), "--horizon", str(MAX_HORIZON_S)]) == 0


def test_bad_counts_exit_2(capsys):
    """Non-positive counts are input errors (exit 2), not tracebacks."""
    assert main(["eval-prediction", "--n", "0"]) == 2
    assert "--n" in capsys.readouterr().err
