"""HiL manoeuvres: simulated seconds per wall second, against a bare per-step state update in the same run."""

from __future__ import annotations

import time

import numpy as np

from benchmarks.common import best_time, check
from pipeline.hil.compare import compare_gains
from pipeline.hil.models import EngineParams, VehicleParams
from pipeline.hil.simulate import MANEUVER_NAMES, maneuvers, simulate_hil
from pipeline.model.params import TABLE1, TABLE3, Gains, GearPair
from pipeline.model.statespace import closed_loop
from pipeline.signals.simulate import zoh


def _bare_loop(n: int) -> None:
    """Baseline: the least any per-step loop does, one ZOH update of the 14 states a step."""
    cl = closed_loop(TABLE1, GearPair(2, 2), TABLE3)
    Ad, Bd = zoh(cl.A, cl.B, 1e-3)
    x, u = np.zeros(14), np.ones(4)
    for _ in range(n):
        x = Ad @ x + Bd @ u


def main() -> int:
    """Run; return the number of missed targets."""
    eng, veh = EngineParams(), VehicleParams()
    mans = maneuvers(eng)
    simulated = sum(mans[m].duration for m in MANEUVER_NAMES)
    t0 = time.perf_counter()
    for name in MANEUVER_NAMES:
        simulate_hil(TABLE1, GearPair(2, 2), TABLE3, veh, eng, mans[name])
    wall = time.perf_counter() - t0
    steps = round(simulated * 1000)
    bare = best_time(lambda: _bare_loop(10_000), repeat=3) / 10_000 * steps
    print(f"  seven manoeuvres, {simulated:.0f} s simulated at 1 kHz: {wall:.2f} s "
          f"({wall / bare:.1f}x a bare 14-state update loop of the same steps, {bare:.2f} s)")
    t0 = time.perf_counter()
    compare_gains(TABLE1, GearPair(5, 5), {"current": TABLE3, "recommended": Gains(0.87, 58.0, 0.0, 100.0)}, veh, eng)
    t_cmp = time.perf_counter() - t0
    print(f"  hil compare of one gear pair (tip-in, tip-out, two gain sets): {t_cmp:.2f} s")
    missed = check("HiL simulation, simulated s per wall s", simulated / wall, 40.0, unit="x")
    missed += check("per-step cost against the bare update loop", wall / bare, 10.0, higher_is_better=False, unit="x")
    return missed + check("hil compare, one gear pair", t_cmp, 1.0, higher_is_better=False, unit=" s")
