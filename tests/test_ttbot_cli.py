"""The command line: version, the `sim fly` contract, clear errors for bad input, README's commands exist."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ttbot import __version__
from ttbot.cli import build_parser, main

BALLS = [
    {"pos": [1.5, 0.0, 0.3], "vel": [-5.0, 0.0, 1.0], "spin": [0.0, 0.0, 0.0]},
    {"pos": [1.5, 0.2, 0.3], "vel": [-5.0, 0.0, 1.0], "spin": [0.0, -150.0, 0.0]},
    {"pos": [1.5, 0.0, 0.3], "vel": [-2.0, 5.0, 0.5], "spin": [0.0, 0.0, 0.0]},
]


def ttbot(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "ttbot.cli", *args], capture_output=True, text=True, timeout=300
    )


def test_version():
    """`ttbot --version` prints the package version."""
    p = ttbot("--version")
    assert p.returncode == 0 and __version__ in p.stdout


def test_sim_fly_contract(tmp_path, capsys):
    """One JSON line per ball, in order: bounce time and centre, or null with a reason."""
    f = tmp_path / "balls.jsonl"
    f.write_text("".join(json.dumps(b) + "\n" for b in BALLS))
    assert main(["sim", "fly", "--balls", str(f), "--json"]) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert len(rows) == 3
    assert rows[0]["bounce_t"] > 0 and len(rows[0]["bounce_pos"]) == 3
    assert rows[1]["bounce_t"] < rows[0]["bounce_t"]  # topspin dives: it lands earlier
    assert rows[2]["bounce_t"] is None and "floor" in rows[2]["reason"]


def test_bad_ball_file_names_file_and_line(tmp_path):
    """A bad line 2 exits with code 2 and one line naming the file and the line, no traceback."""
    f = tmp_path / "bad.jsonl"
    f.write_text(json.dumps(BALLS[0]) + "\n" + '{"pos": [1, 0], "vel": [-5, 0, 1], "spin": [0, 0, 0]}\n')
    p = ttbot("sim", "fly", "--balls", str(f), "--json")
    assert p.returncode == 2
    assert f"{f}:line 2" in p.stderr and "Traceback" not in p.stderr
    assert p.stdout == ""  # nothing ran on partial input


def test_unknown_robot_is_a_clear_error():
    """An unknown robot name lists the known ones."""
    p = ttbot("sim", "render", "--robot", "r2d2", "--out", "/tmp/never.png")
    assert p.returncode == 2 and "kr6" in p.stderr and "Traceback" not in p.stderr


def readme_commands() -> list[list[str]]:
    text = (Path(__file__).parents[1] / "README.md").read_text()
    cmds = []
    for line in re.findall(r"^ttbot [^\n#]+", text, flags=re.M):
        words = [w for w in line.split() if not w.startswith("-")][1:]
        path = []
        for w in words:
            if "|" in w:
                w = w.split("|")[0]
            if not re.fullmatch(r"[a-z][a-z-]*", w):
                break
            path.append(w)
        cmds.append(path)
    return cmds


@pytest.mark.parametrize("path", readme_commands(), ids=" ".join)
def test_readme_commands_exist(path):
    """Every `ttbot ...` command the README shows is a real command."""
    parser = build_parser()
    sub = parser
    for word in path:
        actions = [a for a in sub._actions if a.__class__.__name__ == "_SubParsersAction"]
        if not actions:
            break  # a positional argument (a node name), not a subcommand
        choices = actions[0].choices
        assert word in choices, f"`ttbot {' '.join(path)}`: no command {word!r}"
        sub = choices[word]


def test_ball_model_option_flies_that_ball(tmp_path):
    """`--ball-model FILE` makes the command fly that ball (a fresh process, as a user runs it): more drag
    lands the ball shorter, the same file through $TTBOT_BALL_MODEL lands it at the same point; a bad
    file is one line naming it and the field, exit 2."""
    import os

    balls = tmp_path / "balls.jsonl"
    balls.write_text(json.dumps(BALLS[0]) + "\n")
    x = {}
    for cd in (0.3, 0.6):
        f = tmp_path / f"cd{cd}.toml"
        f.write_text(f"drag_coefficient = {cd}\n")
        p = ttbot("rollout", "--balls", str(balls), "--json", "--ball-model", str(f))
        assert p.returncode == 0, p.stderr
        x[cd] = json.loads(p.stdout.splitlines()[0])["bounce_pos"][0]
    assert x[0.6] > x[0.3] + 0.02  # the ball flies toward -x: more drag, a shorter flight
    env = {**os.environ, "TTBOT_BALL_MODEL": str(tmp_path / "cd0.6.toml")}
    p = subprocess.run(
        [sys.executable, "-m", "ttbot.cli", "rollout", "--balls", str(balls), "--json"],
        capture_output=True, text=True, timeout=300, env=env,
    )  # fmt: skip
    assert json.loads(p.stdout.splitlines()[0])["bounce_pos"][0] == x[0.6]
    bad = tmp_path / "bad.toml"
    bad.write_text("drag_coefficient = -1\n")
    p = ttbot("rollout", "--balls", str(balls), "--json", "--ball-model", str(bad))
    assert p.returncode == 2 and "bad.toml" in p.stderr and "drag_coefficient" in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1


def test_report_onto_a_file_is_refused_before_the_trials(tmp_path, capsys):
    """`trials --report` onto an existing file, or under one, exits 2 in one line before any trial runs
    (it failed with a traceback after all the trials, and printed no JSON); the file is left as it was."""
    f = tmp_path / "summary.txt"
    f.write_text("mine")
    for report in (f, f / "sub"):
        assert main(["trials", "--n", "1", "--camera-mode", "projected", "--report", str(report)]) == 2
        captured = capsys.readouterr()
        assert captured.err.count("\n") == 1 and f"--report {report}: {f} is a file" in captured.err
        assert captured.out == ""
    assert f.read_text() == "mine"


def test_the_readme_ball_file_example_plays(tmp_path, capsys):
    """The README's example ball bounces on the robot's half (x < 0), and a trial with it counts."""
    from ttbot.trials import TrialsConfig, run_trials

    text = (Path(__file__).parents[1] / "README.md").read_text()
    section = text.split("### Ball files", 1)[1]
    line = section.split("```", 2)[1].strip()
    f = tmp_path / "readme.jsonl"
    f.write_text(line + "\n")
    assert main(["sim", "fly", "--balls", str(f), "--json"]) == 0
    x, y, _ = json.loads(capsys.readouterr().out)["bounce_pos"]
    assert -1.37 < x < 0 and abs(y) < 0.7625
    result = run_trials(TrialsConfig(n=1, balls=str(f), camera_mode="projected"), progress=False)
    assert result.summary["counted"] == 1


# issue 15's bad inputs: the command line ({tmp}: the folder of `_write_bad_files`), what its error names
BAD_INPUTS = {
    "1 deep JSON": ("sim fly --json --balls {tmp}/deep.jsonl", "nested too deeply"),
    "2 ball target": ("sim fly --json --balls {tmp}/target.jsonl", "off the opponent's half"),
    "4 no stereo pair": ("eval-perception --n 1 --rig {tmp}/nopairs.yaml", "no stereo pairs"),
    "5 trigger_hz fast": ("eval-perception --n 1 --rig {tmp}/rate.yaml", "`trigger_hz` = 'fast'"),
    "5 not UTF-8": ("eval-perception --n 1 --rig {tmp}/latin1.yaml", "not a UTF-8 text file"),
    "6 random weights": ("bench predict --weights {tmp}/random.pt", "random.pt: not a weights file"),
    "6 bare tensor": ("bench predict --weights {tmp}/tensor.pt", "holds a Tensor"),
    "7 target inf": ("trials --n 1 --target inf,0", "TrialsConfig.target = (inf, 0.0)"),
    "9 horizon 1e300": ("rollout --balls {tmp}/ball.jsonl --horizon 1e300", "--horizon 1e+300"),
    "11 1e10 m/s": ("sim fly --json --balls {tmp}/fast.jsonl", "m/s a ball can fly"),
}  # fmt: skip


def _write_bad_files(tmp: Path) -> None:
    import torch

    from perception.rig import bundled_rig_path

    ball = {"pos": [1.5, 0.0, 0.3], "vel": [-7.0, 0.0, 1.0], "spin": [0.0, 0.0, 0.0]}
    camera = "{name: a, width: 640, height: 480, K: [[600,0,320],[0,600,240],[0,0,1]]}"
    rig = bundled_rig_path().read_text()
    files = {
        "deep.jsonl": '{"pos": ' + "[" * 100_000 + "]" * 100_000 + "}\n",
        "target.jsonl": json.dumps({**ball, "target": [-0.9, 0.0]}) + "\n",
        "fast.jsonl": json.dumps({**ball, "vel": [-1e10, 0.0, 1.0]}) + "\n",
        "ball.jsonl": json.dumps(ball) + "\n",
        "nopairs.yaml": f"cameras:\n- {camera}\n",
        "rate.yaml": rig.replace("trigger_hz: 200.0", "trigger_hz: fast"),
    }
    for name, text in files.items():
        (tmp / name).write_text(text)
    (tmp / "latin1.yaml").write_bytes("# caméra\n".encode("latin-1"))
    (tmp / "random.pt").write_bytes(np.random.default_rng(0).bytes(1000))
    torch.save(torch.zeros(3), tmp / "tensor.pt")


@pytest.mark.parametrize("case", BAD_INPUTS)
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, case):
    """Each bad input of issue 15 exits 2 with one stderr line naming the problem, and prints nothing."""
    _write_bad_files(tmp_path)
    command, what = BAD_INPUTS[case]
    assert main(command.format(tmp=tmp_path).split()) == 2
    captured = capsys.readouterr()
    assert captured.err.startswith("ttbot: error: ") and captured.err.count("\n") == 1
    assert what in captured.err and captured.out == ""


def test_deeply_nested_ball_file_is_one_line_in_a_real_process(tmp_path):
    """Run as a user runs it, the RecursionError of a deeply nested line is gone: exit 2, one line."""
    _write_bad_files(tmp_path)
    command, what = BAD_INPUTS["1 deep JSON"]
    p = ttbot(*command.format(tmp=tmp_path).split())
    assert p.returncode == 2 and p.stderr.count("\n") == 1
    assert what in p.stderr and "Traceback" not in p.stderr
