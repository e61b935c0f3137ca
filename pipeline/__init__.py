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

__version__ = "0.2.0"
