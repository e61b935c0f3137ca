"""benchcal: identified driveline models and calibrated M2 speed-controller gains for a transmission HiL bench."""

import os

# One BLAS thread per process unless the user says otherwise: the tool's matrices are small (12-14 states,
# batches of a few thousand), where a threaded BLAS only contends (the demo's fit takes 13.6 s with two
# OpenBLAS threads and 5.7 s with one); its parallelism is over processes (--jobs, Dask).  Set before numpy
# is first imported, which no module of this package does before this line.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

__version__ = "0.2.0"
