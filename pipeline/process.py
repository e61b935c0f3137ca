"""The process settings the ``benchcal`` command runs with, applied by its entry point, never on import.

:func:`apply_process_defaults` is called first thing by the console script (:func:`pipeline.cli.run`, and so
``python -m pipeline.cli``), by ``make bench`` and by the tests, before numpy is loaded.  ``import pipeline``
and every module of the package change nothing in the process: a program that imports the library keeps its
own threads, pages and allocator.  Each setting yields to the environment (the user's value wins), and
``BENCHCAL_PROCESS_DEFAULTS=0`` turns all of them off.
"""

from __future__ import annotations

import os

#: Set to ``0`` to run the command with the process exactly as the environment made it.
PROCESS_DEFAULTS_ENV = "BENCHCAL_PROCESS_DEFAULTS"

#: The BLAS thread counts set to 1 unless the environment gives them.
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def apply_process_defaults() -> bool:
    """Set the command's process defaults, unless the environment says otherwise; whether any were applied.

    - **One BLAS thread per process** (``OPENBLAS_NUM_THREADS`` and kin): the tool's matrices are small
      (12-14 states, batches of a few thousand), where a threaded BLAS only contends (the demo's fit took
      13.6 s with two OpenBLAS threads and 5.7 s with one); its parallelism is over processes (``--jobs``,
      Dask).  Effective only before numpy is first imported.
    - **No madvised transparent huge pages** for numpy's arrays (``NUMPY_MADVISE_HUGEPAGE=0``): the tool
      allocates and frees arrays of tens of MB per stage, and a fresh huge page is zeroed and mapped whole.
      On the 2-core machine the project is measured on, the demo's ``run --force`` spent 7.6-9.6 s in the
      kernel with them and 4.1-4.4 s without; the fit took 5.0 s with them and 3.7 s without.
    - **glibc's malloc keeps freed memory** for the next arrays (:func:`keep_freed_memory`).

    Returns
    -------
    bool
        False when ``BENCHCAL_PROCESS_DEFAULTS=0`` left the process alone, else True.
    """
    if os.environ.get(PROCESS_DEFAULTS_ENV, "1").strip() == "0":
        return False
    for var in BLAS_THREAD_VARIABLES:
        os.environ.setdefault(var, "1")
    os.environ.setdefault("NUMPY_MADVISE_HUGEPAGE", "0")
    keep_freed_memory()
    return True


def keep_freed_memory() -> None:
    """Keep what the process frees for its next arrays (glibc's malloc), instead of handing it back.

    By default a block of more than some MB is mapped fresh and unmapped when freed, so that every large
    array of a stage (600 000 samples x 14 states is 67 MB) is faulted in page by page again: on the
    machine the project is measured on, a 60 s simulation took 200-220 ms that way and 106-122 ms with the
    freed memory reused.  Left alone where the user tunes malloc (``MALLOC_MMAP_THRESHOLD_`` or
    ``MALLOC_TRIM_THRESHOLD_``), and where the C library is not glibc (no ``mallopt``).
    """
    if any(k in os.environ for k in ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_")):
        return
    import ctypes

    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return
    for option in (-3, -1):                       # M_MMAP_THRESHOLD, M_TRIM_THRESHOLD
        mallopt(option, ctypes.c_int(2**31 - 1))
