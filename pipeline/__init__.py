"""benchcal: identified driveline models and calibrated M2 speed-controller gains for a transmission HiL bench.

Importing the package (or any of its modules) changes nothing in the process; the command's process settings
(BLAS threads, huge pages, malloc) are applied by its entry point (:mod:`pipeline.process`).
"""

__version__ = "0.2.0"
