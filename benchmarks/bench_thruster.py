"""A described bench at 22 bodies (the thruster, 44 states): FRF time against python-control, loop throughput,
and the damping fit's analytic Jacobian against differences."""

from __future__ import annotations

import control
import numpy as np

from benchmarks.common import best_time, check
from pipeline.identify.fit import FitData, Objective
from pipeline.io.benchfile import load_bench
from pipeline.model.bench import Bench
from pipeline.model.benchfrf import BenchModel, bench_response, closed_loop_frfs, open_loop_frf, speed_state_space
from pipeline.model.frf import log_grid
from pipeline.model.params import TABLE3, Gains


def main() -> int:
    """Run; return the number of missed targets."""
    bench = load_bench("thruster")
    f = log_grid(0.5, 2000.0, 2000)
    w = 2 * np.pi * f
    A, B, C, D = speed_state_space(bench.mck())
    sys_ct = control.ss(A, B, C, D)

    def ours() -> np.ndarray:
        return open_loop_frf(bench, f).H

    def ct() -> np.ndarray:
        return np.asarray(control.frequency_response(sys_ct, w, squeeze=False).complex)

    t_ours, t_ct = best_time(ours), best_time(ct, repeat=3)
    H, ref = ours(), ct()
    err = float(np.max(np.abs(H - ref) / np.abs(ref).max(axis=-1, keepdims=True)))
    print(f"  {A.shape[0]}-state open loop, {C.shape[0]} outputs x {B.shape[1]} inputs, {f.size} frequencies "
          f"(description to FRF): ours {t_ours * 1e3:.2f} ms, python-control {t_ct * 1e3:.1f} ms")
    missed = check("speed-up vs control.frequency_response at 44 states", t_ct / t_ours, 10.0, unit="x")
    missed += check("max |diff| / FRF peak vs python-control", err, 2e-8, higher_is_better=False)

    rng = np.random.default_rng(0)
    n_sets = 1000
    G = np.column_stack([rng.uniform(0.01, 0.2, n_sets), rng.uniform(0.1, 5, n_sets),
                         rng.uniform(0, 1e-3, n_sets), rng.uniform(1e-3, 1e-2, n_sets)])
    fc = log_grid(0.5, 500.0, 400)
    t_cl = best_time(lambda: closed_loop_frfs(bench, fc, G), repeat=3, min_time=0.0)
    rst, _ = closed_loop_frfs(bench, fc, G)
    one, _ = closed_loop_frfs(bench, fc, Gains(*G[7]))
    same = float(np.max(np.abs(rst.H[:, 0, 7] - one.H[:, 0]) / np.abs(one.H[:, 0]).max(axis=-1, keepdims=True)))
    missed += check(f"closed-loop RST and DR of all 24 bodies, {n_sets} gain sets x {fc.size} frequencies",
                    n_sets / t_cl, 2000.0, unit=" sets/s")
    missed += check("one set of the batch against the set alone", same, 1e-12, higher_is_better=False)
    return missed + _fit_jacobian(bench)


def _fit_jacobian(bench: Bench) -> int:
    """The damping fit's Jacobian at 22 bodies: analytic against the differences ``least_squares`` would take."""
    free = bench.damping_names
    ff = log_grid(2.0, 400.0, 1000)
    data = []
    for loop, inp, gains in (("open", "T_drive", None), ("closed", "w_ref", TABLE3), ("closed", "T_load", TABLE3)):
        for out in ("w_J1", "w_J22"):
            H = bench_response(bench, loop, inp, (out,), None, gains, ff)[0]
            data.append(FitData(test_id=loop + inp, name=f"{out}/{inp}", gears=(), gains=gains, freq=ff, H=H,
                                coherence=np.full(ff.size, 0.99), chain=np.ones(ff.size, complex), loop=loop,
                                input=inp, output=out))
    fun = Objective(data, BenchModel(bench), free)
    theta = np.log(np.maximum([float(bench.parameters[n]) for n in free], 1e-4))

    def differences() -> np.ndarray:       # scipy's "2-point": one evaluation per free parameter and the centre
        r0 = fun(theta)
        cols = [(fun(theta + 1e-7 * np.eye(len(free))[i]) - r0) / 1e-7 for i in range(len(free))]
        return np.column_stack(cols)

    t_an, t_fd = best_time(lambda: fun.jac(theta), repeat=3), best_time(differences, repeat=3)
    # accuracy against central differences: one-sided ones carry the second-order solve's 1e-9 round-off
    J, step = fun.jac(theta), 1e-4 * np.eye(len(free))
    central = np.column_stack([(fun(theta + step[i]) - fun(theta - step[i])) / 2e-4 for i in range(len(free))])
    err = float(np.max(np.abs(J - central)) / np.abs(J).max())
    print(f"  fit Jacobian, {len(free)} dampings x {len(data)} FRFs x {ff.size} bins: analytic {t_an * 1e3:.0f} ms, "
          f"differences {t_fd * 1e3:.0f} ms")
    missed = check(f"analytic fit Jacobian vs differences at {len(free)} free dampings", t_fd / t_an, 5.0, unit="x")
    return missed + check("max |analytic - central differences| / max |analytic|", err, 1e-5, higher_is_better=False)
