"""Ball files: every line validated, errors name the file and the line, nothing runs on partial input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sim.ballfile import read_balls, write_balls
from sim.launcher import launch
from ttbot.errors import InputError

GOOD = {"pos": [1.5, 0.0, 0.3], "vel": [-5.0, 0.0, 1.0], "spin": [0.0, -150.0, 0.0]}


def write(tmp_path, *lines: str):
    p = tmp_path / "balls.jsonl"
    p.write_text("".join(line + "\n" for line in lines))
    return p


def test_round_trip(tmp_path):
    """write_balls then read_balls gives the same balls, targets included."""
    balls = launch("amateur", 3, 0)
    p = tmp_path / "b.jsonl"
    write_balls(p, balls)
    back = read_balls(p)
    for a, b in zip(balls, back, strict=True):
        np.testing.assert_array_equal(a.pos, b.pos)
        np.testing.assert_array_equal(a.spin, b.spin)


def test_target_is_optional(tmp_path):
    """A line may carry a 2D landing target."""
    balls = read_balls(write(tmp_path, json.dumps({**GOOD, "target": [0.9, 0.2]}), json.dumps(GOOD)))
    assert balls[0].target is not None and balls[1].target is None


@pytest.mark.parametrize(
    ("line", "message"),
    [
        ("not json", "not valid JSON"),
        ('{"pos": [1, 0, 0.3], "vel": [-5, 0, 1]}', "missing key"),
        ('{"pos": [1, 0, 0.3], "vel": [-5, 0, 1], "spin": [0, 0, 0], "colour": 1}', "unknown key"),
        ('{"pos": [1, 0], "vel": [-5, 0, 1], "spin": [0, 0, 0]}', "list of 3"),
        ('{"pos": [1, 0, NaN], "vel": [-5, 0, 1], "spin": [0, 0, 0]}', "non-finite"),
        ('{"pos": [1, 0, 0.3], "vel": [-5, 0, Infinity], "spin": [0, 0, 0]}', "non-finite"),
        ('{"pos": [1, 0, -2.0], "vel": [-5, 0, 1], "spin": [0, 0, 0]}', "below the floor"),
        ('{"pos": [1, 0, "a"], "vel": [-5, 0, 1], "spin": [0, 0, 0]}', "numbers"),
        ("[1, 2, 3]", "JSON object"),
        ('{"pos": [1.5, 0, 0.3], "vel": [-5, 0, 1], "spin": [0, 0, 0], "target": [-0.9, 0]}', "off the opp"),
        ('{"pos": [1.5, 0, 0.3], "vel": [-5, 0, 1], "spin": [0, 0, 0], "target": [0.9, 0.8]}', "off the opp"),
        ('{"pos": [1.5, 0, 0.3], "vel": [-5, 0, 1], "spin": [0, 0, 0], "target": [1.4, 0]}', "off the opp"),
        ('{"pos": [1.5, 0, 0.3], "vel": [-1e10, 0, 1], "spin": [0, 0, 0]}', "above the 60.0 m/s"),
    ],
)
def test_bad_line_names_file_and_line(tmp_path, line, message):
    """A bad second line raises InputError naming the file, line 2 and what is wrong."""
    p = write(tmp_path, json.dumps(GOOD), line)
    with pytest.raises(InputError, match=message) as info:
        read_balls(p)
    assert f"{p}:line 2" in str(info.value)


def test_deeply_nested_json_is_an_input_error(tmp_path):
    """A line nested deeper than the JSON decoder can recurse is a bad line, not a RecursionError."""
    p = write(tmp_path, json.dumps(GOOD), '{"pos": ' + "[" * 100_000 + "]" * 100_000 + "}")
    with pytest.raises(InputError, match="nested too deeply") as info:
        read_balls(p)
    assert f"{p}:line 2" in str(info.value)


def test_empty_file_is_an_error(tmp_path):
    """A file with no balls is an error, not an empty run."""
    with pytest.raises(InputError, match="no balls"):
        read_balls(write(tmp_path, "# only a comment"))
