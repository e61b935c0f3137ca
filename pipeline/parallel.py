"""Independent work items spread over forked processes, which inherit what the parent holds.

A stage with items that do not depend on each other (the tests of a campaign to ingest, the figures of a
report to draw) hands :func:`fork_map` a function of the item's index.  Forked children need nothing
pickled but the results, so the function may close over anything (records, figures, settings).  Where the
platform cannot fork, or this process may not have children (a daemonic worker), or it runs other
threads, or there is one item, the items are done here, in order.  (A child forked while another thread
holds a lock, a Dask client's event loop for one, waits on that lock forever: a test run hung so.)
"""

from __future__ import annotations

import multiprocessing
import os
import threading
from collections.abc import Callable, Iterator
from typing import Any

_WORK: Callable[[int], Any] | None = None


def _call(i: int) -> tuple[int, bool, Any]:
    """Item ``i``'s result, or the exception it raised (handed back for the parent to deal with)."""
    if _WORK is None:  # pragma: no cover - only a child started without fork_map would get here
        msg = "fork_map: no work in this process"
        raise RuntimeError(msg)
    try:
        return i, True, _WORK(i)
    except Exception as err:
        return i, False, err


def _worker_start() -> None:
    """A worker's start: default signals, and its BLAS on one thread.

    SIGTERM is the pool's way to stop a worker: a handler inherited from the parent (``benchcal run``
    unwinds on SIGTERM) would run only in the main thread, and a worker blocked waiting for work while
    the signal went to its BLAS thread never stopped (a test run hung so).  SIGINT is the parent's to
    handle: it stops the pool.  The workers share the cores already; OpenBLAS's own threads in each
    forked child (two on this 2-core machine) made the fit's profile 2.6 times slower in two workers
    than in one process, and 1.9 times faster with one thread each.
    """
    import signal

    from threadpoolctl import threadpool_limits

    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threadpool_limits(1)


#: How many processes share this machine's cores (:func:`share_cores`): each takes its part.
_SHARERS = 1


def share_cores(processes: int) -> None:
    """Take ``1/processes`` of the cores: this process is one of ``processes`` that run at once.

    ``benchcal run --jobs N`` runs N campaigns at once; each one's forked workers and BLAS threads then
    take its share of the cores instead of every core each.
    """
    import numpy  # noqa: F401 - the BLAS must be loaded for the limit to hold it
    from threadpoolctl import threadpool_limits

    global _SHARERS
    _SHARERS = max(1, processes)
    threadpool_limits(max(1, (os.cpu_count() or 1) // _SHARERS))


def default_workers() -> int:
    """One process per CPU, at most 4 (divided among the processes that share the cores)."""
    return max(1, min(4, os.cpu_count() or 1) // _SHARERS)


def can_fork() -> bool:
    """Whether this process may fork workers safely: the platform forks, it is not daemonic, no other thread."""
    return ("fork" in multiprocessing.get_all_start_methods() and not multiprocessing.current_process().daemon
            and threading.active_count() == 1)


def fork_results(fn: Callable[[int], Any], n: int, workers: int | None = None,
                 done: Callable[[int, int], None] | None = None) -> list[Any]:
    """``[fn(0), ..., fn(n - 1)]`` by :func:`fork_map`; the first exception an item raised is raised here.

    ``done(i, count)`` is called as each item comes back (``count`` of ``n`` so far), for a progress bar.
    """
    out: dict[int, Any] = {}
    for i, ok, result in fork_map(fn, n, workers):
        if not ok:
            raise result
        out[i] = result
        if done:
            done(i, len(out))
    return [out[i] for i in range(n)]


def fork_map(fn: Callable[[int], Any], n: int, workers: int | None = None) -> Iterator[tuple[int, bool, Any]]:
    """``(i, ok, result or exception)`` for i in 0..n-1, in the order they finish.

    ``fn(i)`` runs in forked processes (``workers``, default :func:`default_workers`) when there are two
    items or more and :func:`can_fork`; an exception it raises comes back as the result with ``ok`` False.
    """
    global _WORK
    k = min(n, workers if workers is not None else default_workers())
    pool = None
    if k > 1 and can_fork():
        _WORK = fn
        try:
            pool = multiprocessing.get_context("fork").Pool(k, initializer=_worker_start)
        except (OSError, AssertionError):          # no children here: do the work in this process
            pool = None
    try:
        if pool is not None:
            with pool:
                yield from pool.imap_unordered(_call, range(n))
            return
        _WORK = fn
        for i in range(n):
            yield _call(i)
    finally:
        _WORK = None
