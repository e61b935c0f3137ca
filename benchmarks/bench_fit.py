"""The damping fit of the default campaign, and its model evaluation against a per-frequency solve."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.common import best_time, check
from pipeline.identify.fit import model_of, residuals
from pipeline.model.statespace import closed_loop, open_loop
from pipeline.stages.synth import synth_campaign
from tests.stagecalls import campaign_params, fit_stage, frf_campaign, ingest_campaign, load_fit_data

_DOF = {"w1_T6": 6, "w3_T6": 8, "w6_T6": 11}


def _solve_evaluation(params, data) -> list[np.ndarray]:
    """Baseline: each FRF of the fit data from its state space, one ``solve`` per frequency."""
    out = []
    for d in data:
        if d.name.endswith("_T6"):
            ss = open_loop(params, d.gears)
            b, row = ss.B[:, 1], _DOF[d.name]
        else:
            ss = closed_loop(params, d.gears, d.gains)
            row = 11
        n = ss.A.shape[0]
        h = np.empty(d.freq.size, complex)
        for k, f in enumerate(d.freq):
            jw = 2j * np.pi * f
            if not d.name.endswith("_T6"):
                # RST: [T1, theta_ref, w_ref, a_ref] = [0, 1/jw, 1, jw]; DR: [1, 0, 0, 0]
                u = np.array([0.0, 1 / jw, 1.0, jw]) if "RST" in d.name else np.array([1.0, 0, 0, 0])
                b = ss.B @ u
            h[k] = np.linalg.solve(jw * np.eye(n) - ss.A, b)[row]
        out.append(h * d.chain)
    return out


def main() -> int:
    """Run; return the number of missed targets."""
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        synth_campaign(root / "raw" / "c", seed=0)
        ingest_campaign(root / "raw" / "c", root / "processed")
        processed = root / "processed" / "c"
        frf_campaign(processed)
        t0 = time.perf_counter()
        res, _, _ = fit_stage(processed)
        t_fit = time.perf_counter() - t0
        data = load_fit_data(processed)
        params = campaign_params(processed)
        ours = best_time(lambda: residuals(params, data), repeat=5)
        plain = best_time(lambda: _solve_evaluation(params, data), repeat=3, min_time=0.1)
        bins = sum(d.freq.size for d in data)
        diff = max(float(np.max(np.abs(model_of(params, d) / h - 1))) for d, h in
                   zip(data, _solve_evaluation(params, data), strict=True))
    print(f"  fit: {res.n_evaluations} model evaluations over {len(data)} FRFs ({bins} bins), {t_fit:.2f} s "
          f"including the estimator-bias simulations and the refit")
    print(f"  one evaluation of every FRF: ours {1e3 * ours:.2f} ms, per-frequency solve {1e3 * plain:.1f} ms "
          f"({plain / ours:.0f}x)")
    missed = check("fit of the default campaign [s]", t_fit, 10.0, higher_is_better=False, unit=" s")
    missed += check("model evaluation: speed-up over the per-frequency solve", plain / ours, 10.0, unit="x")
    missed += check("model FRFs vs the per-frequency solve (max relative difference)", diff, 1e-8,
                    higher_is_better=False)
    return missed
