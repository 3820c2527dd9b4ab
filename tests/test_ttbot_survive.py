"""Runs that survive: `ttbot trials` as a real subprocess with its nodes as real processes.

A node killed mid-run is named within seconds and the trials finished before it are kept (exit 3, the
summary marked incomplete); no signal to the run, SIGKILL included, leaves a node or worker process behind
or a temporary file; Ctrl-C stops the run at once, in one line, exit 130; a report is written all or
nothing. The figures (time from the kill to
the run's end, from Ctrl-C to exit) are printed, not asserted: tests do not time the machine.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from sim.launcher import launch
from sim.referee import EventKind, Outcome
from ttbot.nodes.sim_node import TrialRecord
from ttbot.report import print_table, write_report
from ttbot.trial_stats import summarize
from ttbot.trials import TrialsConfig, TrialsResult

ROOT = Path(__file__).resolve().parents[1]
TRIALS = ["--camera-mode", "projected", "--predictor", "physics", "--processes"]


def _stat(pid: int) -> tuple[str, int] | None:
    """(state, parent pid) of a process from /proc, None when it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text.rsplit(")", 1)[1].split()  # after "pid (comm)", which may hold spaces
    return fields[0], int(fields[1])


def alive(pid: int) -> bool:
    st = _stat(pid)
    return st is not None and st[0] != "Z"  # a zombie has ended; only its exit status waits to be read


def descendants(pid: int) -> set[int]:
    """Every live process below `pid`."""
    parent = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and (st := _stat(int(entry.name))) is not None and st[0] != "Z":
            parent[int(entry.name)] = st[1]
    found, frontier = set(), {pid}
    while frontier:
        frontier = {p for p, pp in parent.items() if pp in frontier} - found
        found |= frontier
    return found


def cmdline(pid: int) -> list[str]:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().decode().split("\0")
    except OSError:
        return []


def _sigint_default() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


class Trials:
    """`ttbot trials ARGS` as a subprocess, its stdout and stderr read as they come."""

    def __init__(self, args: list[str], tmp_path: Path, **popen) -> None:
        # a terminal's foreground job: SIGINT handled, whatever this process inherited (a shell starts a
        # background job of a script with SIGINT ignored, and Python keeps an ignored SIGINT ignored)
        popen.setdefault("preexec_fn", _sigint_default)
        self.tmp = tmp_path / "tmp"
        self.tmp.mkdir()
        env = {**os.environ, "PYTHONPATH": str(ROOT), "MUJOCO_GL": "egl", "TMPDIR": str(self.tmp)}
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "ttbot.cli", "trials", *args],
            cwd=ROOT,
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            **popen,
        )
        self.out = {"stdout": b"", "stderr": b""}
        self._readers = [
            threading.Thread(target=self._read, args=(name, f), daemon=True)
            for name, f in (("stdout", self.proc.stdout), ("stderr", self.proc.stderr))
        ]
        for th in self._readers:
            th.start()

    def _read(self, name: str, f) -> None:
        while chunk := os.read(f.fileno(), 4096):
            self.out[name] += chunk

    @property
    def stdout(self) -> str:
        return self.out["stdout"].decode(errors="replace")

    @property
    def stderr(self) -> str:
        return self.out["stderr"].decode(errors="replace")

    def wait_for(self, text: str, timeout: float = 120.0) -> None:
        """Wait until `text` is on stderr (tqdm's progress: "| 1/3 ")."""
        end = time.monotonic() + timeout
        while text not in self.stderr:
            assert self.proc.poll() is None, f"the run ended first:\n{self.stderr}"
            assert time.monotonic() < end, f"no {text!r} on stderr within {timeout} s:\n{self.stderr}"
            time.sleep(0.05)

    def nodes(self, n: int, timeout: float = 60.0) -> dict[int, str]:
        """Wait until `n` node processes (`ttbot run NODE`) run below the run; {pid: node}."""
        end = time.monotonic() + timeout
        while True:
            found = {
                p: c[c.index("run") + 1] for p in descendants(self.proc.pid) if "run" in (c := cmdline(p))
            }
            if len(found) >= n:
                return found
            assert time.monotonic() < end, f"{len(found)} of {n} node processes within {timeout} s"
            time.sleep(0.05)

    def wait(self, timeout: float) -> int:
        rc = self.proc.wait(timeout=timeout)
        for th in self._readers:
            th.join(timeout=5)
        return rc

    def kill(self) -> None:
        """Leave nothing running, whatever the test did."""
        for pid in [self.proc.pid, *descendants(self.proc.pid)]:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        self.proc.wait()


def all_gone(pids: set[int], timeout: float = 10.0) -> set[int]:
    """The processes of `pids` still alive after up to `timeout` [s]."""
    end = time.monotonic() + timeout
    while (left := {p for p in pids if alive(p)}) and time.monotonic() < end:
        time.sleep(0.05)
    return left


def test_a_killed_node_is_named_and_the_finished_trials_are_kept(tmp_path):
    """The predictor's process killed after the first trial: the run ends within seconds naming the
    predictor, exits 3, and its JSON and report keep the finished trial(s), marked incomplete."""
    report = tmp_path / "report"
    run = Trials(["--n", "3", *TRIALS, "--json", "--report", str(report)], tmp_path)
    try:
        run.wait_for("| 1/3 ")
        predictor = next(pid for pid, node in run.nodes(3).items() if node == "predictor")
        os.kill(predictor, signal.SIGKILL)
        t_kill = time.monotonic()
        rc = run.wait(timeout=60)
        print(f"\nkilled predictor: the run was over {time.monotonic() - t_kill:.2f} s after the kill")
    finally:
        run.kill()
    assert rc == 3, run.stderr
    assert "predictor: its process was killed by SIGKILL" in run.stderr
    summary = json.loads(run.stdout.splitlines()[-1])
    assert summary["incomplete"] and summary["incomplete_reason"].startswith("predictor: ")
    assert 1 <= summary["n"] < summary["n_planned"] == 3
    assert sum(summary["outcomes"].values()) == summary["n"]  # rates over the finished trials
    written = json.loads((report / "summary.json").read_text())
    assert written["incomplete"] and written["n"] == summary["n"]
    assert (report / "landing.png").is_file()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL], ids=["SIGTERM", "SIGKILL"])
def test_a_signalled_run_leaves_no_process_and_no_temp_file(tmp_path, sig):
    """SIGTERM (the run unwinds) or SIGKILL (it cannot: its children die with it, prctl PDEATHSIG) to
    `ttbot trials --workers 2 --processes` mid-start: no worker or node process outlives it, and no
    temporary node file is left."""
    run = Trials(["--n", "4", "--workers", "2", *TRIALS], tmp_path)
    try:
        run.nodes(6)
        time.sleep(1.0)  # the nodes are loading their models
        family = descendants(run.proc.pid)
        os.kill(run.proc.pid, sig)
        rc = run.wait(timeout=30)
        left = all_gone(family)
    finally:
        run.kill()
    assert rc == (128 + sig if sig == signal.SIGTERM else -sig), run.stderr  # SIGTERM unwinds: exit 143
    assert not left, [cmdline(p) for p in left]
    assert not list(run.tmp.glob("ttbot-node-*.json"))
    if sig == signal.SIGTERM:
        assert "Traceback" not in run.stderr, run.stderr


def test_ctrl_c_stops_a_run_at_once_in_one_line(tmp_path):
    """Ctrl-C (SIGINT to the run's process group, as a terminal sends it) mid-run with node processes:
    the run stops its nodes and exits 130 with one line, no traceback."""
    run = Trials(["--n", "3", *TRIALS], tmp_path, start_new_session=True)
    try:
        run.wait_for("| 1/3 ")
        family = descendants(run.proc.pid)
        t0 = time.monotonic()
        os.killpg(run.proc.pid, signal.SIGINT)
        rc = run.wait(timeout=30)
        print(f"\nCtrl-C: the run exited {time.monotonic() - t0:.2f} s after it")
        left = all_gone(family)
    finally:
        run.kill()
    assert rc == 130, run.stderr
    assert run.stderr.rstrip().endswith("ttbot: interrupted")
    assert "Traceback" not in run.stderr and "Error" not in run.stderr, run.stderr
    assert not left, [cmdline(p) for p in left]


def result(outcomes: list[Outcome], reason: str | None = None) -> TrialsResult:
    """A result of trials with these outcomes (as the simulator records them), incomplete with `reason`."""
    balls = launch("amateur", len(outcomes), 0)
    records = [
        TrialRecord(
            index=i + 1,
            ball=b,
            target=(0.9, 0.0),
            outcome=o,
            events=[(0.5, EventKind.BOUNCE_ROBOT, (-0.5, 0, 0))],
        )
        for i, (b, o) in enumerate(zip(balls, outcomes, strict=True))
    ]
    summary = summarize(records, {}, 1.0, TrialsConfig(n=3))
    summary.update(n_planned=3, incomplete=reason is not None, incomplete_reason=reason)
    return TrialsResult(summary=summary, records=records)


def test_an_interrupted_report_leaves_the_last_one_as_it_was(tmp_path, monkeypatch):
    """A report write interrupted at its second plot (Ctrl-C, simulated) leaves the last report's files
    byte for byte, and nothing beside the folder; the next write replaces the report and keeps a file of
    the user's in the folder."""
    import matplotlib.figure

    folder = tmp_path / "report"
    write_report(result([Outcome.RETURNED, Outcome.MISSED]), folder)
    before = {f.name: f.read_bytes() for f in folder.iterdir()}
    assert set(before) == {
        "summary.json",
        "trials.csv",
        "landing.png",
        "outcomes.png",
        "prediction_error.png",
    }
    (folder / "notes.txt").write_text("the user's")
    savefig = matplotlib.figure.Figure.savefig

    def interrupted(self, fname, *args, **kwargs):
        if str(fname).endswith("outcomes.png"):
            raise KeyboardInterrupt
        return savefig(self, fname, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", interrupted)
    with pytest.raises(KeyboardInterrupt):
        write_report(result([Outcome.MISSED, Outcome.MISSED]), folder)
    assert {f.name: f.read_bytes() for f in folder.iterdir() if f.name != "notes.txt"} == before
    assert [p.name for p in tmp_path.iterdir()] == ["report"]
    monkeypatch.undo()
    write_report(result([Outcome.MISSED, Outcome.MISSED]), folder)
    assert json.loads((folder / "summary.json").read_text())["outcomes"][Outcome.MISSED] == 2
    assert (folder / "notes.txt").read_text() == "the user's"
    assert [p.name for p in tmp_path.iterdir()] == ["report"]


def test_a_run_that_finished_no_trial_is_reported(tmp_path, capsys):
    """A node that died in the first trial leaves no finished trial: the table, the JSON and the report
    still come, marked incomplete with the reason."""
    empty = result([], reason="perception: its process was killed by SIGKILL")
    print_table(empty.summary)
    row = next(line for line in capsys.readouterr().out.splitlines() if line.startswith("INCOMPLETE"))
    assert row.split(maxsplit=1)[1] == "0 of 3 played: perception: its process was killed by SIGKILL"
    write_report(empty, tmp_path / "report")
    assert json.loads((tmp_path / "report" / "summary.json").read_text())["incomplete"] is True
