"""Progress on the terminal that moves, and a log line per step where stderr is not a terminal.

On a terminal: a rich progress bar per command (and a line per stage of ``benchcal run``) with the item,
its count when the total is known (never ``None``), and a clock that ticks.  The clock is redrawn by a
small thread, which steps aside whenever a stage forks its workers (:func:`pipeline.parallel.fork_guard`:
a process forked while another thread holds a lock can hang on it).  Elsewhere (a log, CI, a pipe): one
line on stderr per step once it is done, with its count and seconds.
"""

from __future__ import annotations

import contextlib
import sys
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

#: Seconds between redraws of the clock on a terminal.
TICK_S = 0.5


class _Ticker:
    """A thread that redraws ``bar`` every :data:`TICK_S` s, stopped while a fork happens."""

    def __init__(self, bar: Any) -> None:
        self.bar = bar
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="benchcal-progress", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None

    def _run(self) -> None:
        while not self._stop.wait(TICK_S):
            self.bar.refresh()

    @contextlib.contextmanager
    def paused(self) -> Iterator[None]:
        running = self._thread is not None
        self.stop()
        try:
            yield
        finally:
            if running:
                self.start()


class _Bar:
    """A rich progress bar with a ticking clock; a context manager."""

    def __init__(self, title: str) -> None:
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        columns = (TextColumn(title + " {task.description:<28}"), BarColumn(), _count_column(),
                   TimeElapsedColumn())
        self.progress = Progress(*columns, transient=True, auto_refresh=False)
        self.ticker = _Ticker(self.progress)

    def __enter__(self) -> _Bar:
        from pipeline.parallel import fork_guard

        self.progress.__enter__()
        self._guard = fork_guard(self.ticker.paused)
        self._guard.__enter__()
        self.ticker.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.ticker.stop()
        self._guard.__exit__(*exc)
        self.progress.__exit__(*exc)

    def add_task(self, description: str, total: float | None = None) -> Any:
        return self.progress.add_task(description, total=total)

    def update(self, task: Any, *, description: str, completed: float, total: float | None) -> None:
        self.progress.update(task, description=description, completed=completed, total=total or None)
        self.progress.refresh()


def _count_column() -> Any:
    """``done/total`` where the total is known, nothing where it is not."""
    from rich.progress import ProgressColumn
    from rich.text import Text

    class Count(ProgressColumn):
        def render(self, task: Any) -> Text:
            return Text(f"{task.completed:g}/{task.total:g}" if task.total else "")

    return Count()


class _LogBar:
    """What the bar says, as log lines on stderr: one per step, when it is done, with its seconds.

    A step is done when its count reaches its total, when the next step starts, or when the command ends
    well; a command that fails prints its one error line and no progress before it.
    """

    def __init__(self, title: str) -> None:
        self.title = title
        #: per task: its step, the step's start, its count, whether its line is out
        self.tasks: dict[int, list[Any]] = {}

    def __enter__(self) -> _LogBar:
        return self

    def __exit__(self, exc_type: Any, *exc: Any) -> None:
        if exc_type is None:
            for task in self.tasks:
                self._done(task)

    def add_task(self, description: str, total: float | None = None) -> int:
        self.tasks[len(self.tasks)] = ["", time.perf_counter(), "", True]
        return len(self.tasks) - 1

    def update(self, task: int, *, description: str, completed: float, total: float | None) -> None:
        step = description.split(": ")[0]
        state = self.tasks[task]
        if step != state[0]:
            if total and state[2].endswith(f" of {total:g})"):   # the next item's start: this one is done
                state[2] = f" ({completed:g} of {total:g})"
            self._done(task)
            self.tasks[task] = state = [step, time.perf_counter(), "", False]
        if total:
            state[2] = f" ({completed:g} of {total:g})"
            if completed >= total:
                self._done(task)

    def _done(self, task: int) -> None:
        step, t0, count, out = self.tasks[task]
        if step and not out:
            print(f"{self.title}: {step}{count}, {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
            self.tasks[task][3] = True


def progress_bar(title: str) -> tuple[Any, Callable[[str, int, int], None]]:
    """A progress display for ``title`` and its ``(item, done, total)`` callback (one task).

    A rich bar with a ticking clock on a terminal, log lines on stderr elsewhere.  The display's
    ``add_task`` and ``update`` take more tasks (``benchcal run``: one per stage).
    """
    bar: Any = _Bar(title) if sys.stderr.isatty() else _LogBar(title)
    task = bar.add_task("", total=None)

    def report(name: str, done: int, total: int) -> None:
        bar.update(task, description=name, completed=done, total=total)

    return bar, report
