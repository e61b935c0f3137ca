"""Time-domain check of a gain set (Fig. 24): a reference step, then a T1 step 2 s later."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from pipeline.model.drive import Drive
from pipeline.model.params import BenchParameters, Gains, GearPair, stage_values
from pipeline.signals.benchtest import simulate_test
from pipeline.signals.excitation import Step
from pipeline.signals.stepinfo import DisturbanceInfo, StepInfo, disturbance_info, stepinfo


@dataclass(frozen=True)
class TimeCheck:
    """Step metrics of theta6' and tau2 theta4' and the disturbance response of both."""

    w6: StepInfo
    w4: StepInfo
    w6_disturbance: DisturbanceInfo
    w4_disturbance: DisturbanceInfo
    t: np.ndarray
    omega6: np.ndarray
    omega4_reduced: np.ndarray
    T6: np.ndarray

    def as_dict(self) -> dict:
        """Metrics only (no time histories).

        Returns
        -------
        dict
            The check's metrics (times [s], overshoot [%], deviations).
        """
        return {"w6": asdict(self.w6), "w4": asdict(self.w4), "w6_disturbance": asdict(self.w6_disturbance),
                "w4_disturbance": asdict(self.w4_disturbance)}


def delayed_step_check(params: BenchParameters, gears: GearPair, gains: Gains, *, speed: float = 20.0,
                       step: float = 10.0, preload: float = 100.0, torque_step: float = 20.0,
                       t_ref: float = 1.0, delay: float = 2.0, duration: float = 6.0, fs: float = 2000.0,
                       drive: Drive | None = None) -> TimeCheck:
    """Simulate Fig. 24 around an operating point and measure it (SI units; times from each step).

    Parameters
    ----------
    params : BenchParameters
        The bench.
    gears : GearPair
        The gear pair.
    gains : Gains
        The drive PID.
    speed, step : float
        The reference's start and step [rad/s].
    preload, torque_step : float
        T1's preload and step [N m].
    t_ref, delay, duration : float
        The reference step's time, the T1 step's delay after it, and the record's length [s].
    fs : float
        The simulation's rate [Hz].
    drive : Drive, optional
        The drive around the PID (:mod:`pipeline.model.drive`); None: Eq. 6.

    Returns
    -------
    TimeCheck
    """
    t = np.arange(0.0, duration, 1.0 / fs)
    sim = simulate_test(params, gears, t, Step(t_ref + delay, torque_step, preload)(t),
                        omega_ref=Step(t_ref, step, speed)(t), gains=gains, drive=drive)
    tau2 = stage_values(params, gears).tau2
    w6, w4 = sim.omega[:, 5], tau2 * sim.omega[:, 3]
    win = t < t_ref + delay
    band = 0.02 * abs(step)
    return TimeCheck(
        w6=stepinfo(t[win] - t_ref, w6[win], target=speed + step),
        w4=stepinfo(t[win] - t_ref, w4[win], target=speed + step),
        w6_disturbance=disturbance_info(t - t_ref - delay, w6, band=band),
        w4_disturbance=disturbance_info(t - t_ref - delay, w4, band=band),
        t=t, omega6=w6, omega4_reduced=w4, T6=sim.T6)
