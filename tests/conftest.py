"""Shared fixtures."""

from __future__ import annotations

import fcntl
import os
from pathlib import Path

import pytest

from pipeline.process import apply_process_defaults

# first, before numpy loads: the tests run with the command's process defaults (one BLAS thread, no madvised
# huge pages, freed memory kept), as `benchcal` itself does
apply_process_defaults()

if os.environ.get("PYTEST_XDIST_WORKER"):
    # one BLAS thread per test process: the workers already take every core, and OpenBLAS's own threads,
    # spinning beside another worker's, made a BLAS-heavy test five times slower than alone
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)

#: Log files written by other tools, shipped with the tests (``tests/data/thirdparty``, see its README).
THIRDPARTY = Path(__file__).resolve().parent / "data" / "thirdparty"


#: The modules that take longest (measured, whole suite), longest first.  pytest-xdist hands a worker a
#: whole module at a time (``--dist loadfile``) in collection order (``--no-loadscope-reorder``, as the
#: Makefile runs it); starting the long ones first keeps one worker from running the longest module alone
#: at the end while the other idles.  Only the order changes, never what runs; a module not named keeps its
#: place after these.
LONGEST_FIRST = ("test_runner.py", "test_report.py", "test_drive.py", "test_coverage.py", "test_index.py",
                 "test_hostile_files.py", "test_hil.py", "test_fit_acceptance.py", "test_bench_identify.py",
                 "test_independent_bench.py", "test_frf_stage.py", "test_bench_logs.py", "test_calibration.py",
                 "test_hostile_inputs.py", "test_architecture.py", "test_tune.py", "test_plan.py", "test_fit.py",
                 "test_bench_campaign.py", "test_ingest.py", "test_fit_misfit.py", "test_synth.py")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Every test on the session's analysed campaign is ``slow`` (it costs a whole campaign's fit); the
    modules of :data:`LONGEST_FIRST` go first, in its order (a stable sort: each module's own order kept)."""
    for item in items:
        if "analysed" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.slow)
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))


@pytest.fixture
def thirdparty() -> Path:
    """Folder of third-party log files (``tests/data/thirdparty``)."""
    return THIRDPARTY


@pytest.fixture(scope="session")
def analysed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The default synthetic campaign taken through ingest, frf, steps and fit: ``processed/c`` (its ``raw/c``
    beside, under the same root).  Tests must not modify it.

    Under pytest-xdist the workers share one copy: the first to need it builds it under a lock in the
    session's common temporary folder, the others wait for it and read it (it costs a whole campaign's fit).
    """
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        return _analyse(tmp_path_factory.mktemp("analysed"))
    shared = tmp_path_factory.getbasetemp().parent / "analysed"
    shared.mkdir(exist_ok=True)
    with open(shared / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            if not (shared / ".done").is_file():
                _analyse(shared)
                (shared / ".done").touch()
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
    return shared / "processed" / "c"


def _analyse(root: Path) -> Path:
    """Synthesise the default campaign under ``root/raw/c`` and take it through the fit: ``root/processed/c``."""
    from pipeline.stages.synth import synth_campaign
    from tests.stagecalls import (
        fit_stage,
        frf_campaign,
        ingest_campaign,
        steps_campaign,
    )

    synth_campaign(root / "raw" / "c", seed=4, force=True)
    assert not ingest_campaign(root / "raw" / "c", root / "processed").failed
    processed = root / "processed" / "c"
    assert not frf_campaign(processed).failed
    steps_campaign(processed)
    fit_stage(processed, n_starts=4)
    return processed
