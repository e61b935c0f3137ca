"""PID calibration: gain-set throughput against a per-frequency solve loop, and the robust 36-pair tune."""

from __future__ import annotations

import os
import time

import numpy as np

from benchmarks.common import check
from pipeline.model.frf import make_plant
from pipeline.model.params import TABLE1, Gains, GearPair, all_forward_pairs
from pipeline.model.requirements import Requirements, requirement_metrics
from pipeline.model.statespace import closed_loop
from pipeline.parallel import Executor
from pipeline.runner.parallel import grid_evaluator
from pipeline.tune.grid import DEFAULT_GRID, grid_sets, tune


def _loop_metrics(gains: np.ndarray, f: np.ndarray) -> list[float]:
    """Baseline: per gain set, the 14-state closed loop solved at every frequency, peaks read off the grid."""
    out = []
    for kp, ki, kd, tf in gains:
        ss = closed_loop(TABLE1, GearPair(5, 5), Gains(kp, ki, kd, tf))
        n = ss.A.shape[0]
        peak = 0.0
        for fi in f:
            jw = 2j * np.pi * fi
            x = np.linalg.solve(jw * np.eye(n) - ss.A, ss.B @ np.array([0.0, 1 / jw, 1.0, jw]))
            peak = max(peak, abs(x[11]))
        out.append(peak)
    return out


def main() -> int:
    """Run; return the number of missed targets."""
    rng = np.random.default_rng(0)
    n_sets = 20_000
    G = np.column_stack([rng.uniform(0.5, 5, n_sets), rng.uniform(10, 200, n_sets), rng.uniform(0, 2, n_sets),
                         rng.uniform(0.01, 100, n_sets)])
    plant = make_plant(TABLE1, GearPair(5, 5))
    t0 = time.perf_counter()
    requirement_metrics(plant, G)
    rate_one = n_sets / (time.perf_counter() - t0)
    pairs = [GearPair(5, 5), GearPair(5, 5)]
    ev = grid_evaluator(Executor(jobs=os.cpu_count()))
    t0 = time.perf_counter()
    ev(TABLE1, pairs, G, Requirements())
    rate_all = 2 * n_sets / (time.perf_counter() - t0)
    f = np.geomspace(0.05, 300.0, 500)
    t0 = time.perf_counter()
    _loop_metrics(G[:20], f)
    rate_loop = 20 / (time.perf_counter() - t0)
    print(f"  gain sets/s (5 metrics, 500-point grid + refinement): one process {rate_one:.0f}, all CPUs "
          f"{rate_all:.0f}; per-frequency solve loop (one peak only) {rate_loop:.1f}")
    print(f"  {'speed-up on one process':<58} {rate_one / rate_loop:12.4g}x")
    missed = check("speed-up with the tool's local processes (default)", rate_all / rate_loop, 200.0, unit="x")

    pairs36 = list(all_forward_pairs())
    t0 = time.perf_counter()
    res = tune(TABLE1, pairs36, mode="robust", grid=DEFAULT_GRID,
               evaluator=grid_evaluator(Executor(jobs=os.cpu_count())))
    t_tune = time.perf_counter() - t0
    print(f"  robust tune: {grid_sets(DEFAULT_GRID).shape[0]} grid sets x 36 pairs, {res.n_evaluated} evaluations, "
          f"{t_tune:.1f} s; {len(res.feasible_pairs)} pairs feasible, a cover of them needs {res.cover_size} sets")
    missed += check("robust tune over 36 gear pairs, default grid", t_tune, 60.0, higher_is_better=False, unit=" s")
    # the drive's view: time-domain limits and the fewest sets, against the frequency-domain-only run
    timed = Requirements(step_overshoot_pct_max=25.0, step_settling_time_s_max=1.0, dist_recovery_time_s_max=1.0)
    t0 = time.perf_counter()
    res_t = tune(TABLE1, pairs36, mode="robust", max_sets=36, requirements=timed, grid=DEFAULT_GRID,
                 evaluator=grid_evaluator(Executor(jobs=os.cpu_count())))
    t_timed = time.perf_counter() - t0
    print(f"  with time-domain limits and --max-sets 36: {t_timed:.1f} s, {t_timed / t_tune:.2f}x the frequency-only "
          f"run; {len(res_t.sets)} sets pass {sum(w >= 0 for w in res_t.worst_margin.values())} pairs")
    missed += check("36 pairs, time-domain limits and the set cover", t_timed, 60.0, higher_is_better=False,
                    unit=" s")
    # verification: the chosen set re-evaluated with the plain 14-state FRF on a 400k-point grid
    from tests.test_tune import _dense_margins

    diff = 0.0
    for p in (GearPair(5, 5), GearPair(1, 6), GearPair(6, 1)):
        dense = _dense_margins(res.gains[str(p)], p, res.requirements)
        diff = max(diff, max(abs(res.margins[str(p)][k] - v) for k, v in dense.items()))
    missed += check("margins vs the plain FRF on a 400k-point grid (max abs difference)", diff, 1e-3,
                    higher_is_better=False)
    return missed
