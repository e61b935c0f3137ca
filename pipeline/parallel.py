"""The one executor of independent work: here, over local processes, or on a Dask cluster.

:class:`Executor` is where every piece of parallel work in benchcal runs: the tests of a campaign to ingest,
the figures of a report to draw, the fit's profile refits, the tune stage's gain-grid chunks, the campaigns
of ``benchcal run``.  ``--jobs N`` and ``--dask SCHEDULER`` build one (:meth:`Executor.of_options`) and mean
the same in every command: the command's independent items over N local processes, or as tasks on that
scheduler.

Local workers are forked by default (:func:`fork_map`): they inherit what the parent holds, so the work may
close over anything (records, figures, settings) and nothing is pickled but the results.  Where the
platform cannot fork, or this process may not have children (a daemonic worker), or it runs other
threads, or there is one item, the items are done here, in order.  (A child forked while another thread
holds a lock, a Dask client's event loop for one, waits on that lock forever: a test run hung so.)  Work
that must start from a fresh interpreter (a whole campaign per worker) asks for ``fresh`` workers (spawned,
with a picklable function); on Dask every task is pickled.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

#: Seconds a Dask client waits for its scheduler before giving up.
DASK_TIMEOUT_S = 10.0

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


#: Context managers that make this process's own threads step aside while workers are forked.
_FORK_GUARDS: list[Callable[[], Any]] = []


@contextlib.contextmanager
def fork_guard(paused: Callable[[], Any]) -> Iterator[None]:
    """While the block runs, ``paused()`` (a context manager) is entered around every fork of workers.

    A thread of this process (a progress bar's clock) registers the pause that stops it, so that workers are
    forked from a process with no other thread (:func:`can_fork`), and it starts again once they are.
    """
    _FORK_GUARDS.append(paused)
    try:
        yield
    finally:
        _FORK_GUARDS.remove(paused)


@contextlib.contextmanager
def _guards_stepped_aside() -> Iterator[None]:
    with contextlib.ExitStack() as stack:
        for paused in list(_FORK_GUARDS):
            stack.enter_context(paused())
        yield


def fork_results(fn: Callable[[int], Any], n: int, workers: int | None = None,
                 done: Callable[[int, int], None] | None = None) -> list[Any]:
    """``[fn(0), ..., fn(n - 1)]`` on local workers (:meth:`Executor.map`); the first exception raised here.

    ``done(i, count)`` is called as each item comes back (``count`` of ``n`` so far), for a progress bar.
    """
    seen = [0]

    def counted(i: int, _: Any) -> None:
        seen[0] += 1
        if done:
            done(i, seen[0])

    return Executor(jobs=workers).map(fn, [(i,) for i in range(n)], done=counted)


def _forked_pool(k: int, initializer: Callable[..., None], initargs: tuple[Any, ...] = ()) -> Any:
    """``k`` forked workers, each starting with ``initializer(*initargs)``; None: the caller works itself.

    None where one worker would do, or this process may not fork (:func:`can_fork`, or no children are
    allowed here).  A progress bar's clock thread steps aside while the workers fork (:func:`fork_guard`).
    """
    if k < 2:
        return None
    with _guards_stepped_aside():
        if not can_fork():
            return None
        try:
            with _frozen_heap():
                return multiprocessing.get_context("fork").Pool(k, initializer=initializer, initargs=initargs)
        except (OSError, AssertionError):
            return None


def _fork_frozen() -> int:
    """``os.fork()`` with this process's heap frozen for the child (:func:`_frozen_heap`): it stays frozen there."""
    import gc

    gc.freeze()
    pid = -1
    try:
        pid = os.fork()
    finally:
        if pid != 0:
            gc.unfreeze()
    return pid


@contextlib.contextmanager
def _frozen_heap() -> Iterator[None]:
    """While workers fork: this process's objects moved out of the collector's reach (``gc.freeze``).

    A forked worker shares this process's memory until it writes to it; a garbage collection in the worker
    would walk every object it inherited and write to each one's header, copying most of the parent's heap
    page by page (hundreds of MB after a run's earlier stages).  Frozen, the inherited objects are not
    collected in the worker; here they are unfrozen again once the workers are forked (the Python manual's
    advice for ``fork`` without ``exec``, at ``gc.freeze``).
    """
    import gc

    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


def _call_item(item: tuple[int, Callable[[Any], Any], Any]) -> tuple[int, bool, Any]:
    """``(i, ok, fn(arg) or the exception it raised)`` of a pickled item (:class:`EarlyPool`)."""
    i, fn, arg = item
    try:
        return i, True, fn(arg)
    except Exception as err:
        return i, False, err


def _early_start(warm: Callable[[], Any] | None) -> None:
    _worker_start()
    if warm is not None:
        with contextlib.suppress(Exception):  # a warm-up is only a head start: the work reports what fails
            warm()


def _serve(conn: Any) -> None:
    """A worker's loop: say its pid, then answer each pickled item ``(i, fn, arg)`` until the pipe closes."""
    conn.send(os.getpid())
    while True:
        try:
            item = conn.recv()
        except (EOFError, OSError):
            return
        result = _call_item(item)
        try:
            conn.send(result)
        except Exception as err:  # a result or an exception that does not pickle: said as one line
            conn.send((result[0], False, RuntimeError(f"{type(err).__name__}: {err}")))


def _zygote(ends: list[Any], warm: Callable[[], Any] | None) -> None:
    """The first worker: warm up, fork the others from itself (they start warm), serve, reap them."""
    import gc

    _early_start(warm)
    gc.freeze()                                           # what it inherited and warmed, kept shared (_frozen_heap)
    siblings = []
    for end in ends[1:]:
        pid = os.fork()
        if pid == 0:
            for other in ends:                            # a pipe a dead worker left open would never end
                if other is not end:
                    other.close()
            _serve(end)
            os._exit(0)
        siblings.append(pid)
    for end in ends[1:]:
        end.close()
    _serve(ends[0])
    for pid in siblings:
        os.waitpid(pid, 0)


class EarlyPool:
    """Forked workers started before their work is known, so that their start overlaps the parent's work.

    One worker is forked at once and runs ``warm()`` (importing and warming up what the work will need) while
    this process goes on; once warm, it forks the others from itself, so they start warm at no cost of their
    own (the warm-up is done once, not once per worker, and the parent's cores are not shared by several
    warm-ups while it loads).  :meth:`imap` sends the work, pickled (a module-level function and its argument
    per item), to whichever worker is free.  The workers talk through pipes, with no thread in this process,
    so other workers may still be forked while these live (:func:`can_fork`).  Where :func:`can_fork` says no,
    or one worker would do, the work is done here, in order.  A context manager: leaving it stops the workers.
    """

    def __init__(self, workers: int | None = None, warm: Callable[[], Any] | None = None) -> None:
        self.workers = workers if workers is not None else default_workers()
        self.warm = warm
        self._conns: list[Any] = []
        self._pids: list[int] = []
        self._zygote = 0

    def __enter__(self) -> EarlyPool:
        if self.workers < 2:
            return self
        with _guards_stepped_aside():
            if not can_fork():
                return self
            pairs = [multiprocessing.Pipe() for _ in range(self.workers)]
            for stream in (sys.stdout, sys.stderr):      # nothing buffered here is written twice
                stream.flush()
            pid = _fork_frozen()
        if pid == 0:  # pragma: no cover - the worker's side (measured by the tests through its results)
            try:
                for mine, _theirs in pairs:
                    mine.close()
                _zygote([theirs for _mine, theirs in pairs], self.warm)
            finally:
                os._exit(0)
        self._zygote = pid
        for mine, theirs in pairs:
            theirs.close()
            self._conns.append(mine)
        return self

    def __exit__(self, *exc: object) -> None:
        for conn in self._conns:
            conn.close()                                  # an idle worker leaves at the end of its pipe
        # a worker still warming up, or busy with what is no longer wanted (the work failed), is stopped
        if self._zygote and (exc[0] is not None or len(self._pids) < len(self._conns)):
            for pid in {self._zygote, *self._pids}:
                with contextlib.suppress(OSError):
                    os.kill(pid, signal.SIGTERM)
        if self._zygote:
            os.waitpid(self._zygote, 0)
        self._conns, self._pids, self._zygote = [], [], 0

    def imap(self, fn: Callable[[Any], Any], args: Sequence[Any]) -> Iterator[tuple[int, bool, Any]]:
        """``(i, ok, fn(args[i]) or the exception it raised)`` in the order they finish.

        ``fn`` must be a module-level function and each argument picklable where the workers run it.  A
        worker that dies (killed, out of memory) fails the item it held, and the others go on without it.
        """
        from multiprocessing.connection import wait

        items = [(i, fn, a) for i, a in enumerate(args)]
        if not self._conns or len(items) < 2:
            yield from map(_call_item, items)
            return
        todo = list(reversed(items))
        held: dict[Any, int | None] = {c: None for c in self._conns if not c.closed}   # worker -> item it holds
        while held and (todo or any(v is not None for v in held.values())):
            ready: list[Any] = wait(list(held))
            for conn in ready:
                try:
                    message: Any = conn.recv()
                except (EOFError, OSError):
                    lost = held.pop(conn)
                    if lost is not None:
                        yield lost, False, RuntimeError(f"a worker stopped (item {lost})")
                    continue
                if isinstance(message, int):
                    self._pids.append(message)            # a worker's hello: its pid, and it is ready
                else:
                    yield message
                held[conn] = None
                if todo:
                    item = todo.pop()
                    try:
                        conn.send(item)
                        held[conn] = item[0]
                    except OSError:                       # it stopped just now: the item waits for another
                        held.pop(conn)
                        todo.append(item)
        for item in reversed(todo):                       # every worker gone: the rest is done here
            yield _call_item(item)


def fork_map(fn: Callable[[int], Any], n: int, workers: int | None = None) -> Iterator[tuple[int, bool, Any]]:
    """``(i, ok, result or exception)`` for i in 0..n-1, in the order they finish.

    ``fn(i)`` runs in forked processes (``workers``, default :func:`default_workers`) when there are two
    items or more and :func:`can_fork`; an exception it raises comes back as the result with ``ok`` False.
    """
    global _WORK
    _WORK = fn                                     # the forked workers inherit it
    pool = _forked_pool(min(n, workers if workers is not None else default_workers()), _worker_start)
    try:
        if pool is not None:
            with pool:
                yield from pool.imap_unordered(_call, range(n))
            return
        for i in range(n):
            yield _call(i)
    finally:
        _WORK = None


@dataclass(frozen=True)
class Executor:
    """Where independent work items run: in this process or ``jobs`` local processes, or on a Dask cluster.

    Attributes
    ----------
    jobs : int or None
        Local worker processes (None: :func:`default_workers`; 1: here, in order).  Not used with ``dask``.
    dask : str or None
        A Dask scheduler's address (``tcp://HOST:PORT``) or scheduler file: every item is a task there.
    dask_timeout : float
        Seconds to wait for the scheduler to answer [s].
    fresh : bool
        Local workers are fresh interpreters (spawned) instead of forks: ``fn`` and its arguments are pickled,
        and ``initializer(*initargs)`` runs first in each.
    initializer, initargs
        What a fresh worker runs at its start (``fresh`` only).
    """

    jobs: int | None = None
    dask: str | None = None
    dask_timeout: float = DASK_TIMEOUT_S
    fresh: bool = False
    initializer: Callable[..., None] | None = None
    initargs: tuple[Any, ...] = ()

    @classmethod
    def of_options(cls, jobs: int | None, dask: str | None, dask_timeout: float = DASK_TIMEOUT_S) -> Executor:
        """The executor of a command's ``--jobs`` and ``--dask`` (checked: a Dask scheduler must answer now)."""
        ex = cls(jobs=jobs, dask=dask, dask_timeout=dask_timeout)
        if dask is not None:
            connect(dask, dask_timeout).close()          # fail now, in one line, if nobody answers
        return ex

    @property
    def parallel(self) -> bool:
        """Whether items may run anywhere but here, one after the other."""
        return self.dask is not None or (self.jobs or default_workers()) > 1

    def imap(self, fn: Callable[..., Any], args: Sequence[tuple[Any, ...]]) -> Iterator[tuple[int, bool, Any]]:
        """``(i, ok, fn(*args[i]) or the exception it raised)`` for every item, in the order they finish."""
        if self.dask is not None:
            yield from self._dask(fn, args)
        elif self.fresh and len(args) > 1 and (self.jobs or default_workers()) > 1:
            yield from self._spawned(fn, args)
        else:
            yield from fork_map(lambda i: fn(*args[i]), len(args), self.jobs)

    def map(self, fn: Callable[..., Any], args: Sequence[tuple[Any, ...]],
            done: Callable[[int, Any], None] | None = None) -> list[Any]:
        """``[fn(*a) for a in args]``; ``done(i, result)`` as each finishes; the first exception raised here."""
        out: dict[int, Any] = {}
        for i, ok, result in self.imap(fn, args):
            if not ok:
                raise result
            out[i] = result
            if done:
                done(i, result)
        return [out[i] for i in range(len(args))]

    def _spawned(self, fn: Callable[..., Any], args: Sequence[tuple[Any, ...]]) -> Iterator[tuple[int, bool, Any]]:
        from concurrent.futures import ProcessPoolExecutor, as_completed

        workers = min(len(args), self.jobs or default_workers())
        with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                                 initializer=self.initializer, initargs=self.initargs) as pool:
            futures = {pool.submit(fn, *a): i for i, a in enumerate(args)}
            for fut in as_completed(futures):
                yield _outcome(futures[fut], fut)

    def _dask(self, fn: Callable[..., Any], args: Sequence[tuple[Any, ...]]) -> Iterator[tuple[int, bool, Any]]:
        from distributed import as_completed

        with connect(str(self.dask), self.dask_timeout) as client:
            futures = {client.submit(fn, *a, pure=False): i for i, a in enumerate(args)}
            for fut in as_completed(list(futures)):
                yield _outcome(futures[fut], fut)


def _outcome(i: int, fut: Any) -> tuple[int, bool, Any]:
    """``(i, ok, result or exception)`` of a finished future."""
    try:
        return i, True, fut.result()
    except Exception as err:
        return i, False, err


def connect(scheduler: str, timeout_s: float = DASK_TIMEOUT_S) -> Any:
    """A ``distributed.Client`` of the scheduler at an address (``tcp://host:port``) or in a scheduler file.

    Raises
    ------
    ConfigError
        A scheduler file that does not exist, or a scheduler that does not answer within ``timeout_s``.
    """
    from pipeline.errors import ConfigError
    from pipeline.io.cluster import scheduler_kwargs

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
