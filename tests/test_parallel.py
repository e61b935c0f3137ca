"""fork_map: the same results in forked processes as here, exceptions handed back, nothing left behind."""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from pipeline import parallel
from pipeline.errors import SignalError
from pipeline.parallel import fork_map


def _work(data: list[np.ndarray]):
    def fn(i: int) -> tuple[int, float]:
        if i == 3:
            msg = f"item {i}: bad"
            raise SignalError(msg)
        return os.getpid(), float(np.sum(data[i] ** 2))
    return fn


@pytest.mark.parametrize("workers", [1, 2])
def test_results_equal_the_serial_ones_and_errors_come_back(workers: int) -> None:
    data = [np.arange(k + 1.0) for k in range(7)]           # closed over: a forked child inherits it
    # forked only where this process may fork (in a full run an earlier test may leave a thread behind)
    forked = workers > 1 and parallel.can_fork()
    got = {i: (ok, r) for i, ok, r in fork_map(_work(data), len(data), workers)}
    assert sorted(got) == list(range(7))
    ok, err = got[3]
    assert not ok
    assert isinstance(err, SignalError)
    assert str(err) == "item 3: bad"
    for i in set(got) - {3}:
        assert got[i][0]
        assert got[i][1][1] == float(np.sum(data[i] ** 2))
    pids = {r[0] for i, (ok, r) in got.items() if ok}
    assert (os.getpid() in pids) == (not forked)
    assert parallel._WORK is None


def test_one_item_is_done_here() -> None:
    ((i, ok, r),) = list(fork_map(lambda i: os.getpid(), 1))
    assert (i, ok, r) == (0, True, os.getpid())


def test_a_process_with_other_threads_does_the_work_itself() -> None:
    """A child forked while another thread holds a lock would wait on it forever: no fork then."""
    import threading

    before = parallel.can_fork()
    stop = threading.Event()
    other = threading.Thread(target=stop.wait, daemon=True)
    other.start()
    try:
        assert not parallel.can_fork()
        pids = {r for _, ok, r in fork_map(lambda i: os.getpid(), 4, 2) if ok}
        assert pids == {os.getpid()}
    finally:
        stop.set()
        other.join()
    assert parallel.can_fork() == before


def test_workers_die_on_sigterm_whatever_the_parent_handles() -> None:
    """A worker has SIGTERM's default action, one BLAS thread, and leaves SIGINT to the parent.

    `benchcal run` unwinds on SIGTERM with a Python handler; a forked worker that inherited it, blocked
    waiting for work while the pool's SIGTERM went to its BLAS thread, never stopped (a full test run
    hung on it for 8 minutes).  The CLI's handler is also back to the caller's after the run.
    """
    import signal

    from threadpoolctl import threadpool_info

    from pipeline.cli.campaigns import _unwind_on_sigterm

    before = signal.getsignal(signal.SIGTERM)
    forks = parallel.can_fork()
    with _unwind_on_sigterm():
        assert signal.getsignal(signal.SIGTERM) not in (before, signal.SIG_DFL)
        got = [r for _, ok, r in fork_map(lambda i: (os.getpid(), signal.getsignal(signal.SIGTERM),
                                                      signal.getsignal(signal.SIGINT),
                                                      [p["num_threads"] for p in threadpool_info()]), 4, 2)]
    assert signal.getsignal(signal.SIGTERM) is before
    assert forks == any(pid != os.getpid() for pid, *_ in got)
    for pid, term, intr, threads in got:
        if pid != os.getpid():               # forked (not where another thread runs)
            assert term == signal.SIG_DFL
            assert intr == signal.SIG_IGN
            assert set(threads) <= {1}


def test_fork_results_are_in_order_and_raise_the_failure() -> None:
    seen: list[tuple[int, int]] = []
    assert parallel.fork_results(lambda i: i * i, 5, 2, done=lambda i, c: seen.append((i, c))) == [0, 1, 4, 9, 16]
    assert sorted(i for i, _ in seen) == list(range(5))
    assert [c for _, c in seen] == [1, 2, 3, 4, 5]
    with pytest.raises(SignalError, match="item 3: bad"):
        parallel.fork_results(_work([np.ones(2)] * 5), 5, 2)


def test_campaigns_run_at_once_share_the_cores() -> None:
    """``run --jobs N``: each campaign process takes 1/N of the cores for its forked workers and its BLAS."""
    import json
    import subprocess
    import sys

    code = ("import json, os\nfrom threadpoolctl import threadpool_info\nfrom pipeline import parallel\n"
            "before = parallel.default_workers()\nparallel.share_cores(2)\n"
            "print(json.dumps([os.cpu_count(), before, parallel.default_workers(),"
            " [p['num_threads'] for p in threadpool_info()]]))")
    env = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS")}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    cpus, before, after, threads = json.loads(out.stdout)
    assert before == min(4, cpus)
    assert after == max(1, min(4, cpus) // 2)
    assert threads
    assert set(threads) == {max(1, cpus // 2)}


def _square_or_fail(x: int) -> int:
    if x == 3:
        msg = "three"
        raise ValueError(msg)
    return x * x


def test_the_executor_runs_here_forked_or_fresh_with_the_same_results() -> None:
    """The one executor: in order with map, the failure raised; imap hands each exception back; fresh
    (spawned) workers run a picklable function as forked ones run a closure."""
    from pipeline.parallel import Executor

    args = [(i,) for i in range(6)]
    for ex in (Executor(jobs=1), Executor(jobs=2), Executor(jobs=2, fresh=True)):
        got = {i: (ok, r if ok else str(r)) for i, ok, r in ex.imap(_square_or_fail, args)}
        assert got == {i: (i != 3, i * i if i != 3 else "three") for i in range(6)}, ex
        assert ex.map(_square_or_fail, [(i,) for i in (0, 1, 2, 4)]) == [0, 1, 4, 16]
        with pytest.raises(ValueError, match="three"):
            ex.map(_square_or_fail, args)
    seen: list[int] = []
    assert Executor(jobs=2).map(lambda i: -i, args, done=lambda i, r: seen.append(r)) == [0, -1, -2, -3, -4, -5]
    assert sorted(seen) == [-5, -4, -3, -2, -1, 0]
    assert not Executor(jobs=1).parallel
    assert Executor(dask="tcp://nowhere:1").parallel


def test_a_dask_scheduler_that_does_not_answer_is_one_line(tmp_path: Path) -> None:
    from pipeline.errors import ConfigError
    from pipeline.parallel import Executor

    with pytest.raises(ConfigError, match="neither a scheduler address"):
        Executor.of_options(2, str(tmp_path / "no-such-file"))
    with pytest.raises(ConfigError, match="--dask-timeout"):
        Executor.of_options(2, "tcp://127.0.0.1:9", 0.0)


_WARMED: list[int] = []


def _warm() -> None:
    _WARMED.append(os.getpid())


def _pid_and_warm(x: int) -> tuple[int, int, bool]:
    if x < 0:
        msg = f"item {x}: negative"
        raise SignalError(msg)
    return x * x, os.getpid(), bool(_WARMED)


@pytest.mark.parametrize("workers", [1, 2])
def test_an_early_pool_warms_its_workers_first_and_hands_back_each_result(workers: int) -> None:
    """Workers forked before the work exists (EarlyPool): each ran ``warm`` before its first item; the
    pickled items' results and exceptions come back by index; one worker means the work is done here."""
    from pipeline.parallel import EarlyPool

    with EarlyPool(workers, warm=_warm) as pool:
        out = {i: (ok, r) for i, ok, r in pool.imap(_pid_and_warm, [3, -1, 5, 7])}
    assert out[0][0]
    assert out[0][1][0] == 9
    assert not out[1][0]
    assert isinstance(out[1][1], SignalError)
    assert [out[i][1][0] for i in (2, 3)] == [25, 49]
    pids = {out[i][1][1] for i in (0, 2, 3)}
    if workers == 1 or not parallel.can_fork():
        assert pids == {os.getpid()}
        assert _WARMED == []                              # nothing forked, nothing warmed here
    else:
        assert os.getpid() not in pids
        assert all(out[i][1][2] for i in (0, 2, 3))       # warmed before the item ran


def _running(pid: int) -> bool:
    """Whether process ``pid`` runs (not gone, not a zombie waiting to be reaped), from ``/proc``."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


#: Run in a fresh interpreter (no thread of pytest's or of an earlier test, so that it forks for real): an
#: early pool whose second worker dies mid-item, one left while warming up, and the freeze counts workers see.
_POOL_SCRIPT = r"""
import gc, json, os, time
from pipeline import parallel
from pipeline.parallel import EarlyPool, fork_map

WARMED = []


def warm():
    WARMED.append(os.getpid())


def die_on_two(x):
    if x == 2:
        os._exit(3)                                       # a worker killed mid-item (out of memory, say)
    return [x + 1, bool(WARMED)]


def freeze_count(_):
    return gc.get_freeze_count()


out = {"can_fork": parallel.can_fork()}
kept = [object() for _ in range(1000)]
with EarlyPool(2, warm=warm) as pool:
    out["results"] = {i: [ok, r if ok else str(r)] for i, ok, r in pool.imap(die_on_two, [0, 1, 2, 3, 4, 5])}
    out["workers"] = list(pool._pids)
out["forked_freeze"] = [c for _i, ok, c in fork_map(lambda i: freeze_count(i), 4, 2) if ok]
with EarlyPool(2) as pool:
    out["early_freeze"] = [c for _i, ok, c in pool.imap(freeze_count, [0, 1, 2, 3]) if ok]
out["parent_freeze"] = gc.get_freeze_count()
out["kept"] = len(kept)
t0 = time.perf_counter()
with EarlyPool(2, warm=lambda: time.sleep(30)):
    pass                                                  # left at once: the warming worker is stopped
out["left_in_s"] = time.perf_counter() - t0
print(json.dumps(out))
"""


@pytest.fixture(scope="module")
def pool_run() -> dict[str, Any]:
    import json
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-c", _POOL_SCRIPT], capture_output=True, text=True, timeout=120,
                          check=True)
    out: dict[str, Any] = json.loads(done.stdout.strip().splitlines()[-1])
    if not out["can_fork"]:
        pytest.skip("this platform cannot fork workers")
    return out


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="no /proc to see the workers in")
def test_an_early_pool_fails_only_the_item_of_a_worker_that_dies_and_starts_warm_workers_once(
        pool_run: dict[str, Any]) -> None:
    """The second worker is forked from the first once that one is warm (the warm-up ran before every item),
    a worker that dies fails the item it held and the other does the rest, and leaving the pool stops every
    worker, also while one is still warming up."""
    out = {int(i): v for i, v in pool_run["results"].items()}
    assert len(out) == 6
    assert not out[2][0]
    assert "stopped" in out[2][1]
    assert {i: r[0] for i, (ok, r) in out.items() if ok} == {i: i + 1 for i in (0, 1, 3, 4, 5)}
    assert all(r[1] for ok, r in out.values() if ok)           # warmed before the item ran
    assert len(set(pool_run["workers"])) == 2
    # every worker gone (one whose first worker died is an orphan: it leaves at the end of its pipe, soon)
    t0 = time.perf_counter()
    while any(_running(pid) for pid in pool_run["workers"]) and time.perf_counter() - t0 < 10:
        time.sleep(0.01)
    assert not any(_running(pid) for pid in pool_run["workers"])
    assert pool_run["left_in_s"] < 10


def test_workers_inherit_the_heap_frozen_and_the_parent_gets_it_back(pool_run: dict[str, Any]) -> None:
    """Forked workers (a pool's or an early pool's) see the parent's objects frozen (no collection of theirs
    walks them, so the pages stay shared); the parent's own collector has them again once the fork is done."""
    assert len(pool_run["forked_freeze"]) == 4
    assert len(pool_run["early_freeze"]) == 4
    assert min(pool_run["forked_freeze"] + pool_run["early_freeze"]) >= pool_run["kept"]
    assert pool_run["parent_freeze"] == 0
