"""Parallel evaluation of gain grids: local processes by default, or a Dask distributed cluster.

The work splits into (gear pair, chunk of gain sets) tasks; each returns its relative margins, so the
result is identical to the serial evaluation whatever the split.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any

import numpy as np

from pipeline.errors import ConfigError
from pipeline.io.cluster import scheduler_kwargs
from pipeline.model.params import BenchParameters, GearPair
from pipeline.model.requirements import Requirements
from pipeline.tune.grid import Progress, evaluate_pairs

CHUNK = 4096


def _task(params: BenchParameters, pair: GearPair, gains: np.ndarray, req: Requirements) -> np.ndarray:
    return evaluate_pairs(params, [pair], gains, req)[0]


def _tasks(pairs: list[GearPair], gains: np.ndarray) -> list[tuple[int, int, int]]:
    return [(i, s, min(s + CHUNK, gains.shape[0])) for i in range(len(pairs)) for s in range(0, gains.shape[0], CHUNK)]


def _sets_done(progress: Progress | None, n_sets: int) -> Progress | None:
    """A per-pair progress callback that counts gain sets evaluated (pair by pair) instead of pairs."""
    if progress is None:
        return None
    return lambda name, done, total: progress(name, done * n_sets, total * n_sets)


def _collect(futs: dict[Any, tuple[int, int, int]], out: np.ndarray, pairs: list[GearPair],
             progress: Progress | None, waiter: Callable[..., Any] = as_completed) -> None:
    """Gather (pair, chunk) results as they finish (``waiter``: the futures' as_completed), reporting progress."""
    total = sum(b - a for _, a, b in futs.values())
    done = 0
    for fut in waiter(list(futs)):
        i, a, b = futs[fut]
        out[i, :, a:b] = fut.result()
        done += b - a
        if progress is not None:
            progress(str(pairs[i]), done, total)


def process_evaluator(workers: int | None = None) -> Callable[..., np.ndarray]:
    """An evaluator that spreads (pair, chunk) tasks over ``workers`` local processes (default: CPUs)."""
    n = workers or os.cpu_count() or 1

    def evaluate(params: BenchParameters, pairs: list[GearPair], gains: np.ndarray, req: Requirements,
                 progress: Progress | None = None) -> np.ndarray:
        tasks = _tasks(pairs, gains)
        if n == 1 or len(tasks) == 1:
            return evaluate_pairs(params, pairs, gains, req, progress=_sets_done(progress, gains.shape[0]))
        out = np.empty((len(pairs), len(req.names()), gains.shape[0]))
        with ProcessPoolExecutor(max_workers=n) as pool:
            futs = {pool.submit(_task, params, pairs[i], gains[a:b], req): (i, a, b) for i, a, b in tasks}
            _collect(futs, out, pairs, progress)
        return out

    return evaluate


#: Seconds a Dask client waits for its scheduler before giving up.
DASK_TIMEOUT_S = 10.0


def connect(scheduler: str, timeout_s: float = DASK_TIMEOUT_S) -> Any:
    """A ``distributed.Client`` of the scheduler at an address (``tcp://host:port``) or in a scheduler file.

    Raises
    ------
    ConfigError
        A scheduler file that does not exist, or a scheduler that does not answer within ``timeout_s``.
    """
    if not timeout_s > 0:
        msg = f"--dask-timeout: expected a number of seconds > 0, got {timeout_s}"
        raise ConfigError(msg)
    kw = scheduler_kwargs(scheduler)
    if "address" in kw and "://" not in scheduler:
        msg = f"--dask {scheduler}: neither a scheduler address (tcp://HOST:PORT) nor an existing scheduler file"
        raise ConfigError(msg)
    from distributed import Client

    try:
        return Client(**kw, timeout=timeout_s)
    except Exception as err:  # distributed raises OSError, TimeoutError or its own errors for a dead scheduler
        msg = f"--dask {scheduler}: no scheduler answered within {timeout_s:g} s ({type(err).__name__}: {err})"
        raise ConfigError(msg) from None


def dask_evaluator(scheduler: str, timeout_s: float = DASK_TIMEOUT_S) -> Callable[..., np.ndarray]:
    """An evaluator that runs the (pair, chunk) tasks on a Dask distributed cluster.

    ``scheduler`` is an address (``tcp://host:port``) or a scheduler file path.
    """
    connect(scheduler, timeout_s).close()        # fail now, in one line, if nobody answers

    def evaluate(params: BenchParameters, pairs: list[GearPair], gains: np.ndarray, req: Requirements,
                 progress: Progress | None = None) -> np.ndarray:
        out = np.empty((len(pairs), len(req.names()), gains.shape[0]))
        with connect(scheduler, timeout_s) as client:
            tasks = _tasks(pairs, gains)
            futs = {client.submit(_task, params, pairs[i], gains[a:b], req, pure=False): (i, a, b)
                    for i, a, b in tasks}
            from distributed import as_completed as dask_completed

            _collect(futs, out, pairs, progress, dask_completed)
        return out

    return evaluate
