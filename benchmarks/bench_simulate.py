"""Time-domain simulation of the 14-state closed loop and the synthetic campaign (issue: synth)."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np
import scipy.signal

from benchmarks.common import best_time, check
from pipeline.model.params import TABLE1, TABLE3, GearPair
from pipeline.model.statespace import closed_loop
from pipeline.signals.excitation import LogChirp
from pipeline.signals.simulate import simulate, zoh
from pipeline.stages.synth import synth_campaign


def main() -> int:
    """Run; return the number of missed targets."""
    fs, duration = 10_000.0, 60.0
    dt = 1 / fs
    t = np.arange(0, duration, dt)
    ss = closed_loop(TABLE1, GearPair(5, 5), TABLE3)
    ref = LogChirp(0.2, 100.0, duration, mean=20.0, amplitude=2.0)(t)
    u = np.column_stack([np.full(t.size, 100.0), np.cumsum(ref) * dt, ref, np.gradient(ref, dt)])
    C = np.eye(14)
    x0 = np.zeros(14)

    t_ours = best_time(lambda: simulate(ss.A, ss.B, u, dt, x0), repeat=5, min_time=0.0)
    t0 = time.perf_counter()
    _, y_lsim, _ = scipy.signal.lsim((ss.A, ss.B, C, np.zeros((14, 4))), u, t, X0=x0, interp=False)
    t_lsim = time.perf_counter() - t0
    Ad, Bd = zoh(ss.A, ss.B, dt)
    _, y_dlsim, _ = scipy.signal.dlsim((Ad, Bd, C, np.zeros((14, 4)), dt), u, x0=x0)
    x = simulate(ss.A, ss.B, u, dt, x0)
    scale = np.abs(y_dlsim).max()
    d_dlsim = float(np.max(np.abs(x - y_dlsim)) / scale)
    d_lsim = float(np.max(np.abs(x - y_lsim)) / scale)
    per_state = np.max(np.abs(x - y_dlsim), axis=0) / np.abs(y_dlsim).max(axis=0)
    print(f"  {t.size} samples x 14 states: ours {t_ours * 1e3:.1f} ms, scipy.signal.lsim {t_lsim * 1e3:.0f} ms")
    missed = check("speed-up vs scipy.signal.lsim (ZOH)", t_lsim / t_ours, 15.0, unit="x")
    print(f"  {'max |difference| vs lsim / max |state|':<58} {d_lsim:12.4g}")
    missed += check("max |difference| vs dlsim on the ZOH system / max |state|", d_dlsim, 1e-8,
                    higher_is_better=False)
    worst = int(np.argmax(per_state))
    print(f"  {'worst state, relative to its own range: ' + ss.states[worst]:<58} {per_state[worst]:12.4g}"
          "   (a filtered acceleration computed from 1e3 rad angles: both methods carry that round-off)")

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        synth_campaign(Path(tmp) / "demo", seed=0)
        t_synth = time.perf_counter() - t0
    missed += check("default synthetic campaign (MCAP, 3 x 60 s chirps at 10 kHz)", t_synth, 30.0,
                    higher_is_better=False, unit=" s")
    return missed
