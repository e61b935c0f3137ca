"""What the figures and the sections share, without matplotlib: labels, units, decimation, runs of bins.

The report's sections describe each figure by the name of the function that draws it and its data
(:class:`pipeline.report.document.Drawing`); the drawing happens in the worker processes.  So the process that
builds the document imports nothing of matplotlib, and these helpers live apart from the figures.
"""

from __future__ import annotations

import numpy as np

LABELS = {"g1": "DCT gear g1", "g2": "MT gear g2", "kp": "Kp [N m/(rad/s)]", "ki": "Ki [N m/rad]",
          "kd": "Kd [N m/(rad/s^2)]", "tf": "tF [s]", "torque_lag_s": "the drive's torque lag [s]"}


def frf_unit(inp: str, out: str) -> str:
    """Unit of an FRF out/inp of the bench's signals (speeds in rad/s, torques in N m)."""
    unit = {"T": "N m", "w": "rad/s"}
    u_out, u_in = unit.get(out[0], "?"), unit.get(inp[0], "?")
    return "-" if u_out == u_in else f"({u_out})/({u_in})"


def plot_indices(freq: np.ndarray, points: int = 1500) -> np.ndarray:
    """Indices of at most about ``points`` bins, evenly spaced in log frequency.

    Indices of at most about ``points`` bins of increasing ``freq`` > 0, evenly spaced in log frequency (every bin
    where the bins are sparser than that), to keep plots light without losing the low end.
    """
    f = np.asarray(freq, dtype=float)
    if f.size <= points:
        return np.arange(f.size)
    grid = np.geomspace(f[0], f[-1], points)
    return np.unique(np.clip(np.searchsorted(f, grid), 0, f.size - 1))


def valid_runs(freq: np.ndarray, valid: np.ndarray) -> list[tuple[float, float]]:
    """The frequency spans [Hz] of the runs of consecutive valid bins (a lone valid bin is a span of one bin)."""
    v = np.asarray(valid, dtype=bool)
    if not v.any():
        return []
    edges = np.diff(np.concatenate([[0], v.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    return [(float(freq[a]), float(freq[b])) for a, b in zip(starts, ends, strict=True)]
