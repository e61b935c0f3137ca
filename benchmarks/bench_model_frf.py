"""Model FRF evaluation and requirement-metric throughput (issue: the bench model)."""

from __future__ import annotations

import control
import numpy as np

from benchmarks.common import best_time, check
from pipeline.model.frf import freqresp, log_grid, make_plant
from pipeline.model.params import TABLE1, TABLE3, GearPair
from pipeline.model.requirements import requirement_metrics
from pipeline.model.statespace import closed_loop


def _errors(H: np.ndarray, ref: np.ndarray) -> tuple[float, float]:
    peak = np.abs(ref).max(axis=-1, keepdims=True)
    err = np.abs(H - ref)
    return float(np.max(err / peak)), float(np.max(err / np.abs(ref)))


def main() -> int:
    """Run; return the number of missed targets."""
    gears = GearPair(5, 5)
    ss = closed_loop(TABLE1, gears, TABLE3).select_outputs(("omega4", "omega6"))
    A, B, C, D = ss.A, ss.B, ss.C, ss.D
    f = log_grid(0.1, 300.0, 2000)
    w = 2 * np.pi * f
    n = A.shape[0]
    sys_ct = control.ss(A, B, C, D)

    def ours() -> np.ndarray:
        return freqresp(A, B, C, D, f)

    def ct() -> np.ndarray:
        return control.frequency_response(sys_ct, w, squeeze=False).complex

    def loop() -> np.ndarray:
        return np.stack([C @ np.linalg.solve(1j * wi * np.eye(n) - A, B) for wi in w], axis=-1)

    t_ours, t_ct, t_loop = best_time(ours), best_time(ct, repeat=3), best_time(loop, repeat=3)
    H = ours()
    g_ct, e_ct = _errors(H, ct())
    g_lp, e_lp = _errors(H, loop())
    print(f"  14-state closed loop, 2 outputs x 4 inputs, {f.size} frequencies: ours {t_ours * 1e3:.3f} ms, "
          f"python-control {t_ct * 1e3:.2f} ms, solve loop {t_loop * 1e3:.2f} ms")
    missed = check("speed-up vs control.frequency_response", t_ct / t_ours, 50.0, unit="x")
    print(f"  {'speed-up vs per-frequency numpy.linalg.solve loop':<58} {t_loop / t_ours:12.4g}x")
    missed += check("max |diff| / FRF peak vs python-control", g_ct, 1e-9, higher_is_better=False)
    missed += check("max element-wise relative diff vs python-control", e_ct, 1e-6, higher_is_better=False)
    missed += check("max |diff| / FRF peak vs solve loop", g_lp, 1e-9, higher_is_better=False)
    missed += check("max element-wise relative diff vs solve loop", e_lp, 1e-6, higher_is_better=False)

    plant = make_plant(TABLE1, gears)
    rng = np.random.default_rng(0)
    n_sets = 10_000
    G = np.column_stack([rng.uniform(0.5, 5, n_sets), rng.uniform(10, 200, n_sets),
                         rng.uniform(0, 2, n_sets), rng.uniform(0.01, 100, n_sets)])
    t_req = best_time(lambda: requirement_metrics(plant, G), repeat=3, min_time=0.0)
    missed += check(f"requirement metrics, {n_sets} gain sets on one gear pair", n_sets / t_req, 5000.0,
                    unit=" sets/s")
    return missed
