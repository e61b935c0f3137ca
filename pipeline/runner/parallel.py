"""The gain-grid evaluator of the tune stage, over the one executor (:class:`pipeline.parallel.Executor`).

The work splits into (gear pair, chunk of gain sets) tasks; each returns its relative margins, so the
result is identical to the serial evaluation whatever the split and wherever the tasks run.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from pipeline.model.drive import IDEAL, Drive
from pipeline.model.params import BenchParameters, GearPair
from pipeline.model.requirements import Requirements
from pipeline.parallel import Executor
from pipeline.tune.grid import Progress, evaluate_pairs

CHUNK = 4096


def _task(params: BenchParameters, pair: GearPair, gains: np.ndarray, req: Requirements, drive: Drive
          ) -> np.ndarray:
    return evaluate_pairs(params, [pair], gains, req, drive=drive)[0]


def _tasks(pairs: list[GearPair], gains: np.ndarray) -> list[tuple[int, int, int]]:
    return [(i, s, min(s + CHUNK, gains.shape[0])) for i in range(len(pairs)) for s in range(0, gains.shape[0], CHUNK)]


def _sets_done(progress: Progress | None, n_sets: int) -> Progress | None:
    """A per-pair progress callback that counts gain sets evaluated (pair by pair) instead of pairs."""
    if progress is None:
        return None
    return lambda name, done, total: progress(name, done * n_sets, total * n_sets)


def grid_evaluator(executor: Executor | None = None) -> Callable[..., np.ndarray]:
    """An evaluator ``(params, pairs, gains, req, progress=None) -> (n_pairs, n_req, n_sets)`` margins.

    The (pair, chunk) tasks run on ``executor`` (default: forked local processes, one per CPU up to 4);
    with one task, or an executor that works here, the grid is evaluated in this process in one call.
    """
    ex = executor or Executor()

    def evaluate(params: BenchParameters, pairs: list[GearPair], gains: np.ndarray, req: Requirements,
                 progress: Progress | None = None, drive: Drive = IDEAL) -> np.ndarray:
        tasks = _tasks(pairs, gains)
        if not ex.parallel or len(tasks) == 1:
            return evaluate_pairs(params, pairs, gains, req, progress=_sets_done(progress, gains.shape[0]),
                                  drive=drive)
        out = np.empty((len(pairs), len(req.names()), gains.shape[0]))
        total, done = gains.shape[0] * len(pairs), 0
        for k, ok, margins in ex.imap(_task, [(params, pairs[i], gains[a:b], req, drive) for i, a, b in tasks]):
            if not ok:
                raise margins
            i, a, b = tasks[k]
            out[i, :, a:b] = margins
            done += b - a
            if progress is not None:
                progress(str(pairs[i]), done, total)
        return out

    return evaluate
