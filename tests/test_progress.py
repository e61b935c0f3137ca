"""Progress that moves: a ticking clock that steps aside for forks, no 'None', log lines off a terminal."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from pipeline.cli import progress


def test_the_clock_thread_steps_aside_while_workers_fork() -> None:
    """In a process of its own (a test worker may hold threads of other tests): the bar's clock is ticking,
    the workers fork all the same, and it ticks again after."""
    code = ("import os, threading, json\nfrom pipeline.cli import progress\nfrom pipeline.parallel import fork_map\n"
            "names = lambda: [t.name for t in threading.enumerate()]\n"
            "with progress._Bar('test'):\n    before = names()\n"
            "    pids = {r for _, ok, r in fork_map(lambda i: os.getpid(), 4, 2) if ok}\n    after = names()\n"
            "print(json.dumps([before, sorted(pids), os.getpid(), after, names()]))\n")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout
    before, pids, me, after, done = json.loads(out.splitlines()[-1])
    assert "benchcal-progress" in before
    assert pids
    assert me not in pids                                     # forked, not run here for want of a fork
    assert "benchcal-progress" in after                       # ticking again
    assert "benchcal-progress" not in done


def test_the_count_never_says_none() -> None:
    bar = progress._Bar("test")
    with bar:
        task = bar.add_task("x")
        column = progress._count_column()
        assert str(column.render(bar.progress.tasks[task])) == ""
        bar.update(task, description="tests", completed=2, total=5)
        assert str(column.render(bar.progress.tasks[task])) == "2/5"


def test_off_a_terminal_one_line_per_step_once_done(capsys: pytest.CaptureFixture[str]) -> None:
    bar, report = progress.progress_bar("ingest")             # stderr is captured: not a terminal
    with bar:
        report("rst_chirp", 1, 3)
        report("rst_chirp", 2, 3)
        report("rst_chirp", 3, 3)
        report("writing", 0, 0)
    lines = capsys.readouterr().err.splitlines()
    assert [line.rsplit(",", 1)[0] for line in lines] == ["ingest: rst_chirp (3 of 3)", "ingest: writing"]
    assert all(line.endswith(" s") for line in lines)
    bar, report = progress.progress_bar("hil simulate")

    def fail() -> None:
        with bar:
            report("simulating", 0, 1)
            msg = "bad engine"
            raise ValueError(msg)

    with pytest.raises(ValueError, match="bad engine"):
        fail()
    assert capsys.readouterr().err == ""                      # a failure's one error line stands alone


def test_a_step_reported_at_its_start_is_counted_done_when_the_next_starts(
        capsys: pytest.CaptureFixture[str]) -> None:
    bar, report = progress.progress_bar("synth")
    with bar:
        report("ol_chirp", 0, 2)                               # each test reported as it starts
        report("rst_chirp", 1, 2)
        report("manifest", 2, 2)
    lines = [line.rsplit(",", 1)[0] for line in capsys.readouterr().err.splitlines()]
    assert lines == ["synth: ol_chirp (1 of 2)", "synth: rst_chirp (2 of 2)", "synth: manifest (2 of 2)"]
