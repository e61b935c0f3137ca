"""The drive's gains judged where they are used: HiL manoeuvres with one gain set against another.

For each manoeuvre and gain set: how well M2 tracks the vehicle model's speed, the driveline's torque
oscillation after the manoeuvre's last phase change (the shuffle of a tip-in or tip-out: its peak-to-peak,
frequency and decay) and the torque peaks at the shafts.  Metrics are vectorised over the samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from scipy.signal import find_peaks

from pipeline.hil.models import EngineParams, VehicleParams
from pipeline.hil.plant import LossParams
from pipeline.hil.simulate import HilResult, Maneuver, maneuvers, simulate_hil
from pipeline.model.drive import Drive
from pipeline.model.params import BenchParameters, Gains, GearPair, stage_values

#: The manoeuvres ``hil compare`` runs by default (the ones that excite the shuffle).
COMPARE_MANEUVERS: tuple[str, ...] = ("tip-in", "tip-out")
#: How long after the last phase change the shuffle is looked at [s].
SHUFFLE_WINDOW = 3.0
#: The metrics of one run, with their units.
METRIC_UNITS: dict[str, str] = {
    "speed_error_rms": "rad/s", "speed_error_max": "rad/s", "vehicle_speed_error_max": "km/h",
    "shuffle_ptp": "N m", "shuffle_freq": "Hz", "shuffle_damping": "-",
    "peak_DMF": "N m", "peak_SA1": "N m", "peak_SA2": "N m", "peak_MT": "N m",
}


def shaft_torques(r: HilResult, params: BenchParameters) -> dict[str, np.ndarray]:
    """The torques [N m] the shafts carry: the DMF, the half shafts SA1 and SA2, and the MT output."""
    th, w = r.theta, r.omega
    p = params
    return {"DMF": p.k_DMF * (th[:, 0] - th[:, 1]) + p.c_DMF * (w[:, 0] - w[:, 1]),
            "SA1": p.k_SA1 * (th[:, 2] - th[:, 3]) + p.c_SA1 * (w[:, 2] - w[:, 3]),
            "SA2": p.k_SA2 * (th[:, 3] - th[:, 4]) + p.c_SA2 * (w[:, 3] - w[:, 4]),
            "MT": r.wheel_torque}


@dataclass(frozen=True)
class Oscillation:
    """A decaying oscillation: peak-to-peak of its largest swing [same unit], frequency [Hz], damping ratio."""

    ptp: float
    freq_hz: float
    damping_ratio: float


def oscillation(t: np.ndarray, y: np.ndarray, t0: float, window: float = SHUFFLE_WINDOW) -> Oscillation:
    """The oscillation of ``y`` in ``[t0, t0 + window]`` from its alternating extrema.

    The swings between successive extrema leave out the step that led to the first one; their largest is
    the peak-to-peak; the frequency is half the inverse of the mean time between extrema, and the decay
    the slope of the swings' logarithm per half cycle (log decrement delta per cycle, zeta =
    delta / sqrt(4 pi^2 + delta^2)).  Fewer than two swings: no frequency and no decay (NaN).
    """
    sel = (t >= t0) & (t <= t0 + window)
    ts, ys = t[sel], y[sel]
    if ys.size < 5:
        return Oscillation(0.0, math.nan, math.nan)
    prom = max(1e-9, 0.02 * float(np.ptp(ys)))
    hi, _ = find_peaks(ys, prominence=prom)
    lo, _ = find_peaks(-ys, prominence=prom)
    idx = np.sort(np.concatenate([hi, lo]))
    if idx.size < 2:
        return Oscillation(0.0, math.nan, math.nan)
    kind = np.isin(idx, hi)
    keep = np.concatenate([[True], kind[1:] != kind[:-1]])      # alternate: a repeated kind keeps its first
    idx = idx[keep]
    swings = np.abs(np.diff(ys[idx]))
    ptp = float(swings.max()) if swings.size else 0.0
    if swings.size < 2:
        return Oscillation(ptp, math.nan, math.nan)
    freq = 0.5 / float(np.mean(np.diff(ts[idx])))
    n = min(swings.size, 8)
    slope = float(np.polyfit(np.arange(n), np.log(np.maximum(swings[:n], 1e-12)), 1)[0])
    delta = max(0.0, -2.0 * slope)
    return Oscillation(ptp, freq, delta / math.sqrt(4 * math.pi**2 + delta**2))


def event_time(man: Maneuver) -> float:
    """When the manoeuvre's last phase change is complete [s] (the shuffle is looked at from there)."""
    last = man.phases[-1]
    return last.t + last.ramp


def run_metrics(r: HilResult, params: BenchParameters, gears: GearPair, vehicle: VehicleParams,
                t_event: float) -> dict[str, float]:
    """The metrics of :data:`METRIC_UNITS` of one run."""
    sv = stage_values(params, gears)
    err = r.omega[:, 5] - r.omega_ref
    err_max = float(np.max(np.abs(err)))
    osc = oscillation(r.t, r.T6, t_event)
    peaks = {f"peak_{k}": float(np.max(np.abs(v))) for k, v in shaft_torques(r, params).items()}
    return {"speed_error_rms": float(np.sqrt(np.mean(err**2))), "speed_error_max": err_max,
            "vehicle_speed_error_max": err_max / sv.tau2 * vehicle.wheel_radius * 3.6,
            "shuffle_ptp": osc.ptp, "shuffle_freq": osc.freq_hz, "shuffle_damping": osc.damping_ratio, **peaks}


@dataclass(frozen=True, eq=False)
class CompareRun:
    """One manoeuvre with one gain set: its time histories and metrics."""

    pair: str
    gains_label: str
    gains: Gains
    maneuver: str
    t_event: float
    result: HilResult
    metrics: dict[str, float]

    def row(self) -> dict[str, Any]:
        """The run as a table row: pair, gains, manoeuvre and the metrics."""
        g = self.gains
        return {"pair": self.pair, "gains": self.gains_label, "kp": g.kp, "ki": g.ki, "kd": g.kd, "tf": g.tf,
                "maneuver": self.maneuver, **self.metrics}


def compare_gains(params: BenchParameters, gears: GearPair, gain_sets: dict[str, Gains], vehicle: VehicleParams,
                  engine: EngineParams, losses: LossParams | None = None,
                  names: tuple[str, ...] = COMPARE_MANEUVERS, *, tail: float = 4.0, rate: float = 1000.0,
                  drive: Drive | None = None) -> list[CompareRun]:
    """Each manoeuvre of ``names`` with each gain set, cut ``tail`` s after its last phase change.

    ``drive``: the M2 drive around the PID (None: the ideal drive of Eq. 6).
    """
    mans = maneuvers(engine)
    out = []
    for name in names:
        man = mans[name]
        t_ev = event_time(man)
        man = replace(man, duration=min(man.duration, t_ev + tail))
        for label, gains in gain_sets.items():
            r = simulate_hil(params, gears, gains, vehicle, engine, man, losses=losses, rate=rate, drive=drive)
            out.append(CompareRun(str(gears), label, gains, name, t_ev, r,
                                  run_metrics(r, params, gears, vehicle, t_ev)))
    return out
