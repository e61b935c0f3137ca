"""The Fig. 24 time response of the closed loop through a drive: a speed-reference step, then a T1 step.

The loop (:func:`pipeline.model.statespace.closed_loop` with its :class:`~pipeline.model.drive.Drive`) is
linear and its inputs are piecewise constant once the reference angle is made a state (theta_ref' =
omega_ref) and the reference acceleration's impulse at the step is applied as the jump it causes
(``B[:, alpha_ref]`` times the step).  So the sampled response is exact: ``z[k] = Phi^k z[0]`` with
``Phi = expm(M dt)`` of the augmented system ``z = [x, theta_ref, omega_ref, T1]``, ``z' = M z``.  The
powers of ``Phi`` for every sample are taken by binary doubling (a dozen batched products, no loop over
samples).  The response is the deviation from the operating point (the loop is linear).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from pipeline.errors import ParameterError
from pipeline.model.drive import IDEAL, Drive
from pipeline.model.params import BenchParameters, Gains, GearPair
from pipeline.model.statespace import StateSpace, closed_loop

#: How each rise time is measured: the fractions of the step between which it is counted.
RISE_DEFINITIONS: dict[str, tuple[float, float]] = {"10-90": (0.1, 0.9), "0-100": (0.0, 1.0)}


@dataclass(frozen=True)
class StepScenario:
    """The Fig. 24 steps (SI units).

    Attributes
    ----------
    step : float
        Height of the speed-reference step [rad/s].
    torque_step : float
        Height of the T1 step [N m], ``delay`` after the reference step.
    delay, after : float
        The reference step's window, and the time measured after the T1 step [s].
    fs : float
        Sampling rate of the response [Hz].
    """

    step: float = 10.0
    torque_step: float = 20.0
    delay: float = 2.0
    after: float = 3.0
    fs: float = 2000.0


@dataclass(frozen=True)
class StepResponse:
    """theta6' (its deviation) against time over both steps: ``t`` [s] from the reference step."""

    t: np.ndarray
    omega6: np.ndarray
    t_disturbance: float


def _powers(Phi: np.ndarray, z0: np.ndarray, n: int) -> np.ndarray:
    """``[Phi^k z0 for k in range(n)]`` (n, len(z0)), by binary doubling over the bits of k."""
    k = np.arange(n)
    Z = np.tile(z0, (n, 1))
    P = Phi
    for bit in range(max(1, int(n - 1).bit_length())):
        on = ((k >> bit) & 1).astype(bool)
        Z[on] = Z[on] @ P.T
        P = P @ P
    return Z


def step_response(params: BenchParameters, gears: GearPair, gains: Gains, drive: Drive = IDEAL,
                  scenario: StepScenario = StepScenario()) -> StepResponse:
    """The Fig. 24 response of theta6' (module doc) through ``drive``.

    Parameters
    ----------
    params : BenchParameters
        The bench.
    gears : GearPair
        The gear pair.
    gains : Gains
        The PID of Eq. 6.
    drive : Drive
        The drive around it (a continuous loop's delay as the state space's Pade approximant,
        :data:`pipeline.model.statespace.PADE_ORDER`; a sampled loop exactly, :mod:`pipeline.model.sampled`,
        on a grid of a whole fraction of its period within 1/fs).
    scenario : StepScenario
        The steps.

    Returns
    -------
    StepResponse
    """
    if drive.sampled:
        return _sampled_step(params, gears, gains, drive, scenario)
    return step_of(closed_loop(params, gears, gains, drive=drive), "omega6", "T1", scenario)


def step_of(sys: StateSpace, speed: str, disturbance: str, scenario: StepScenario = StepScenario()) -> StepResponse:
    """The Fig. 24 response of a closed loop's state ``speed``: the reference step, then the ``disturbance`` step.

    Exact for piecewise-constant inputs (the matrix exponential of the loop augmented with the reference
    and the disturbance as states).

    Parameters
    ----------
    sys : StateSpace
        A closed loop with the inputs ``disturbance`` [N m], ``theta_ref`` [rad], ``omega_ref`` [rad/s] and
        ``alpha_ref`` [rad/s^2] (Eq. 9's, :func:`pipeline.model.statespace.closed_loop`).
    speed : str
        The state whose response is returned [rad/s].
    disturbance : str
        The torque input stepped ``scenario.delay`` after the reference.
    scenario : StepScenario
        The steps.

    Returns
    -------
    StepResponse
        ``omega6`` holds the ``speed`` state's response.
    """
    n = sys.A.shape[0]
    i_t1, i_th, i_om, i_al = (sys.inputs.index(k) for k in (disturbance, "theta_ref", "omega_ref", "alpha_ref"))
    M = np.zeros((n + 3, n + 3))                   # z = [x, theta_ref, omega_ref, T1]
    M[:n, :n] = sys.A
    M[:n, n] = sys.B[:, i_th]
    M[:n, n + 1] = sys.B[:, i_om]
    M[:n, n + 2] = sys.B[:, i_t1]
    M[n, n + 1] = 1.0                              # theta_ref' = omega_ref
    dt = 1.0 / scenario.fs
    Phi = expm(M * dt)
    m1 = round(scenario.delay * scenario.fs)
    m2 = round(scenario.after * scenario.fs) + 1
    z0 = np.zeros(n + 3)
    z0[:n] = sys.B[:, i_al] * scenario.step        # the impulse of alpha_ref at the step
    z0[n + 1] = scenario.step
    Z1 = _powers(Phi, z0, m1 + 1)
    z1 = Z1[-1].copy()
    z1[n + 2] = scenario.torque_step
    Z2 = _powers(Phi, z1, m2)
    w6 = sys.states.index(speed)
    y = np.concatenate([Z1[:-1, w6], Z2[:, w6]])
    return StepResponse(t=np.arange(y.size) * dt, omega6=y, t_disturbance=m1 * dt)


def _sampled_step(params: BenchParameters, gears: GearPair, gains: Gains, drive: Drive, scenario: StepScenario
                  ) -> StepResponse:
    """:func:`step_response` of a sampled loop: exact at T/N, N the fewest points per period within 1/fs."""
    from pipeline.model.sampled import discrete_loop, simulate_sampled

    T = drive.sample_time_s
    n_sub = max(1, math.ceil(T * scenario.fs - 1e-9))
    loop = discrete_loop(params, gears, gains, drive, n_sub)
    m1 = round(scenario.delay / T)
    K = m1 + round(scenario.after / T) + 1
    k = np.arange(K)
    T1 = np.where(np.repeat(k, n_sub) >= m1, scenario.torque_step, 0.0)
    x, _ = simulate_sampled(loop, scenario.step * T * k, np.full(K, scenario.step), T1)
    return StepResponse(t=np.arange(K * n_sub) * (T / n_sub), omega6=x[:, 11], t_disturbance=m1 * T)


def step_metrics(r: StepResponse, scenario: StepScenario = StepScenario(), *, rise: str = "10-90",
                 settling_band: float = 0.02) -> dict[str, float]:
    """The Fig. 24 numbers of a response, each named with its definition (``definitions`` below).

    Parameters
    ----------
    r : StepResponse
        From :func:`step_response`.
    scenario : StepScenario
        Its steps.
    rise : {"10-90", "0-100"}
        The rise time's definition (:data:`RISE_DEFINITIONS`).
    settling_band : float
        The settling band as a fraction of the step (also the T1 step's recovery band).

    Returns
    -------
    dict of str to float
        ``overshoot_pct``, ``rise_time_s``, ``settling_time_s``, ``peak_time_s`` of the reference step;
        ``dist_peak_deviation_rad_s`` and ``dist_recovery_time_s`` of the T1 step (nan where never reached).
    """
    from pipeline.signals.stepinfo import disturbance_info, stepinfo

    if rise not in RISE_DEFINITIONS:
        msg = f"rise: expected one of {', '.join(RISE_DEFINITIONS)}, got {rise!r}"
        raise ParameterError(msg)
    if not 0.0 < settling_band < 1.0:
        msg = f"settling band: expected a fraction in (0, 1), got {settling_band!r}"
        raise ParameterError(msg)
    win = r.t < r.t_disturbance
    s = stepinfo(r.t[win], r.omega6[win], y0=0.0, yfinal=scenario.step, settling_band=settling_band,
                 rise_limits=RISE_DEFINITIONS[rise])
    d = disturbance_info(r.t - r.t_disturbance, r.omega6, band=settling_band * abs(scenario.step))
    return {"overshoot_pct": s.overshoot_pct, "rise_time_s": s.rise_time, "settling_time_s": s.settling_time,
            "peak_time_s": s.peak_time, "dist_peak_deviation_rad_s": d.peak_deviation,
            "dist_recovery_time_s": d.recovery_time}


def definitions(rise: str, settling_band: float) -> dict[str, str]:
    """What each of :func:`step_metrics`'s numbers means, printed beside it."""
    lo, hi = RISE_DEFINITIONS[rise]
    band = f"{settling_band:.0%}"
    return {
        "overshoot_pct": "largest excess of theta6' over the step's final value (the reference), % of the step",
        "rise_time_s": f"time from {lo:.0%} to {hi:.0%} of the step ({rise})",
        "settling_time_s": f"last exit from the band +-{band} of the step around the reference",
        "peak_time_s": "time of the largest deviation from the start",
        "dist_peak_deviation_rad_s": "largest deviation of theta6' after the T1 step [rad/s]",
        "dist_recovery_time_s": f"last exit from +-{band} of the reference step after the T1 step",
    }


def closed_loop_mode(params: BenchParameters, gears: GearPair, gains: Gains, drive: Drive = IDEAL
                     ) -> tuple[float, float]:
    """The first (lowest) oscillating closed-loop mode: natural frequency [Hz] and damping ratio [-].

    It is what sets the reference step's overshoot.
    """
    if drive.sampled:
        from pipeline.model.sampled import discrete_loop, loop_eigenvalues

        lam = loop_eigenvalues(discrete_loop(params, gears, gains, drive))[0]
    else:
        lam = np.linalg.eigvals(closed_loop(params, gears, gains, drive=drive).A)
    osc = lam[lam.imag > 1e-9 * max(1.0, float(np.abs(lam).max()))]
    if osc.size == 0:
        return math.nan, math.nan
    first = osc[np.argmin(np.abs(osc))]
    wn = float(abs(first))
    return wn / (2.0 * math.pi), float(-first.real / wn)
