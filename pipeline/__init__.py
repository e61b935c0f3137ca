"""benchcal: identified driveline models and calibrated M2 speed-controller gains for a transmission HiL bench."""

import os

# One BLAS thread per process unless the user says otherwise: the tool's matrices are small (12-14 states,
# batches of a few thousand), where a threaded BLAS only contends (the demo's fit takes 13.6 s with two
# OpenBLAS threads and 5.7 s with one); its parallelism is over processes (--jobs, Dask).  Set before numpy
# is first imported, which no module of this package does before this line.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
# No transparent huge pages for numpy's large arrays (numpy asks for them with madvise where the kernel
# allows it), unless the user says otherwise: the tool allocates and frees arrays of tens of MB per stage,
# and a fresh huge page is zeroed and mapped whole.  On the 2-core machine the project is measured on, the
# demo campaign's `run --force` spent 7.6-9.6 s in the kernel with them and 4.1-4.4 s without: 19.4-20.2 s
# against 17.0-17.6 s in all, the fit 5.0 s against 3.7 s, the validation 2.3-3.1 s against 1.2-1.5 s.
os.environ.setdefault("NUMPY_MADVISE_HUGEPAGE", "0")


def _keep_freed_memory() -> None:
    """Keep what the process frees for its next arrays (glibc's malloc), instead of handing it back.

    By default a block of more than some MB is mapped fresh and unmapped when freed, so that every large
    array of a stage (600 000 samples x 14 states is 67 MB) is faulted in page by page again: on the
    machine the project is measured on, a 60 s simulation took 200-220 ms that way and 106-122 ms with the
    freed memory reused.  Left alone where the user tunes malloc (``MALLOC_*_THRESHOLD_``), and where the C
    library is not glibc (no ``mallopt``).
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


_keep_freed_memory()

__version__ = "0.2.0"
