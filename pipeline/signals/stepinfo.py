"""Step-response metrics with the definitions of MATLAB's ``stepinfo``, and disturbance-step metrics.

For a response y(t) to a step applied at t = 0, with initial value y0 and final value yf:
rise time from 10 % to 90 % of the change yf - y0 (first crossings, linear interpolation); settling time,
the last time |y - yf| leaves the band of 2 % of |yf - y0|; overshoot 100 (peak - yf)/(yf - y0) (>= 0);
peak max |y - y0| and its time; steady-state error against a target.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import scipy.signal

from pipeline.errors import ConfigError, SignalError
from pipeline.records import TestRecord
from pipeline.signals.excitation import find_excitation


@dataclass(frozen=True, slots=True)
class StepInfo:
    """Metrics of one step response (times [s] from the step)."""

    rise_time: float
    settling_time: float
    overshoot_pct: float
    undershoot_pct: float
    peak: float
    peak_time: float
    initial: float
    final: float
    steady_state_error: float


def _first_crossing(t: np.ndarray, y: np.ndarray, level: float) -> float:
    above = y >= level
    if not above.any():
        return math.nan
    k = int(np.argmax(above))
    if k == 0:
        return float(t[0])
    return float(t[k - 1] + (level - y[k - 1]) * (t[k] - t[k - 1]) / (y[k] - y[k - 1]))


def stepinfo(t: np.ndarray, y: np.ndarray, *, y0: float | None = None, yfinal: float | None = None,
             settling_band: float = 0.02, rise_limits: tuple[float, float] = (0.1, 0.9),
             target: float | None = None) -> StepInfo:
    """Step metrics of samples ``y`` at times ``t`` [s] (t = 0 at the step).

    ``y0`` defaults to y at the first t >= 0 sample, ``yfinal`` to the mean of the last 5 % of the record.

    Parameters
    ----------
    t : (n,) ndarray
        Times [s], the step at 0.
    y : (n,) ndarray
        The response.
    y0, yfinal : float, optional
        The levels before and after.
    settling_band : float
        The band, a fraction of the step.
    rise_limits : (float, float)
        The rise time's fractions of the step.
    target : float, optional
        The level the overshoot is measured against (default ``yfinal``).

    Returns
    -------
    StepInfo
        Rise and settling times [s] (nan where not reached), overshoot [%], peak and its time [s].

    Raises
    ------
    SignalError
        If the response does not change (yf == y0).
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    after = t >= 0
    t, y = t[after], y[after]
    if t.size < 3:
        msg = "step: fewer than 3 samples after the step"
        raise SignalError(msg)
    y0 = float(y[0]) if y0 is None else float(y0)
    yf = float(np.mean(y[-max(1, y.size // 20):])) if yfinal is None else float(yfinal)
    dy = yf - y0
    if dy == 0:
        msg = "step: the response does not change (final value equals initial value)"
        raise SignalError(msg)
    s = math.copysign(1.0, dy)
    z = (y - y0) * s                      # normalised to a rising response
    span = abs(dy)
    tr = _first_crossing(t, z, rise_limits[1] * span) - _first_crossing(t, z, rise_limits[0] * span)
    outside = np.abs(y - yf) > settling_band * span
    if not outside.any():
        ts = 0.0
    else:
        k = int(np.flatnonzero(outside)[-1])
        if k + 1 >= t.size:
            ts = math.nan                  # never settles within the record
        else:                             # interpolate the last exit from the band (e0 > b >= e1)
            e0, e1 = abs(y[k] - yf), abs(y[k + 1] - yf)
            b = settling_band * span
            ts = float(t[k] + (e0 - b) / (e0 - e1) * (t[k + 1] - t[k]))
    kp = int(np.argmax(np.abs(y - y0)))
    peak = float(np.abs(y - y0)[kp])
    over = max(0.0, 100.0 * (z.max() - span) / span)
    under = max(0.0, -100.0 * z.min() / span)
    sse = float(yf - target) if target is not None else math.nan
    return StepInfo(rise_time=tr, settling_time=ts, overshoot_pct=over, undershoot_pct=under, peak=peak,
                    peak_time=float(t[kp]), initial=y0, final=yf, steady_state_error=sse)


@dataclass(frozen=True, slots=True)
class DisturbanceInfo:
    """Response to a disturbance step: the largest deviation from the level before it, and the recovery."""

    peak_deviation: float
    peak_deviation_pct: float
    peak_time: float
    recovery_time: float
    level: float
    band: float


def disturbance_info(t: np.ndarray, y: np.ndarray, *, band: float) -> DisturbanceInfo:
    """Metrics of a response to a disturbance step.

    Metrics of samples ``y`` at ``t`` [s] (t = 0 at the disturbance): the level is the mean of the samples just before
    it (t < 0, at most the last 5 % of them); recovery is the last exit from ``level +- band``.

    Parameters
    ----------
    t : (n,) ndarray
        Times [s], the disturbance at 0.
    y : (n,) ndarray
        The response.
    band : float
        The recovery band, in the unit of ``y``.

    Returns
    -------
    DisturbanceInfo
        The level, the peak deviation (and in % of the level), its time [s] and the recovery time [s].
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    before = y[t < 0]
    if before.size < 3:
        msg = "disturbance step: fewer than 3 samples before the disturbance"
        raise SignalError(msg)
    level = float(np.mean(before[-max(3, before.size // 20):]))
    tt, yy = t[t >= 0], y[t >= 0]
    dev = yy - level
    k = int(np.argmax(np.abs(dev)))
    outside = np.abs(dev) > band
    rec = 0.0 if not outside.any() else (math.nan if outside[-1] else float(tt[np.flatnonzero(outside)[-1] + 1]))
    return DisturbanceInfo(peak_deviation=float(dev[k]), peak_deviation_pct=100.0 * float(abs(dev[k]) / abs(level))
                           if level else math.nan, peak_time=float(tt[k]), recovery_time=rec, level=level, band=band)


#: The kinds of test that step metrics apply to.
STEP_KINDS = ("rst_step", "step_disturbance")
#: Every speed is low-passed to this [Hz] before its step metrics, whatever its rate: a zero-phase
#: 4th-order Butterworth (forward and back).  The speed loop's responses lie below 10 Hz; what a 50 Hz
#: filter removes is sensor noise (a counter's speed at 10 kHz carries about 0.8 rad/s rms of it) and the
#: torsional ringing above 50 Hz, so that the metrics do not depend on where and how fast a test was logged.
STEP_FILTER_HZ = 50.0
#: The settling and recovery bands are at least this many times the filtered speed's noise (its RMS
#: about the mean before the step), so that noise alone never keeps a response from settling.
NOISE_BAND_FACTOR = 4.0


def metric_speed(y: np.ndarray, fs: float) -> np.ndarray:
    """A speed as the step metrics see it: low-passed to :data:`STEP_FILTER_HZ`, zero phase.

    A record sampled at four times that rate or less is taken as it is.

    Parameters
    ----------
    y : (n,) ndarray
        Speed samples [rad/s].
    fs : float
        Their rate [Hz].

    Returns
    -------
    (n,) ndarray
        [rad/s]
    """
    if fs <= 4.0 * STEP_FILTER_HZ or y.size < 30:
        return np.asarray(y, dtype=float)
    sos = scipy.signal.butter(4, STEP_FILTER_HZ, fs=fs, output="sos")
    return np.asarray(scipy.signal.sosfiltfilt(sos, y), dtype=float)


def noise_rms(t: np.ndarray, y: np.ndarray, t_step: float) -> float:
    """RMS of ``y`` about its mean before ``t_step`` (the last second at most); 0 without such samples.

    Parameters
    ----------
    t : (n,) ndarray
        Times [s].
    y : (n,) ndarray
        Samples.
    t_step : float
        The step's time [s].

    Returns
    -------
    float
        In the unit of ``y``.
    """
    before = y[(t < t_step) & (t >= t_step - 1.0)]
    return float(np.std(before)) if before.size >= 3 else 0.0


def record_step_metrics(rec: TestRecord, *, settling_band: float = 0.02) -> dict[str, Any]:
    """Step metrics of θ̇6 (and every other mapped speed) for one step test.

    Each speed is first :func:`metric_speed`; the settling band is ``settling_band`` of the step or
    :data:`NOISE_BAND_FACTOR` times the filtered speed's noise before the step, the larger (the band used
    is in the result, with the noise).

    Parameters
    ----------
    rec : TestRecord
        A step test (``rst_step`` or ``step_disturbance``).
    settling_band : float
        A fraction of the step.

    Returns
    -------
    dict
        Per signal the metrics of :func:`stepinfo` (times [s], overshoot [%]), and for a disturbance step
        those of :func:`disturbance_info`.
    """
    ref = find_excitation(rec.entry, "w_ref", "step")
    if ref is None:
        msg = f"test {rec.test_id!r}: no step excitation of 'w_ref' in the manifest entry"
        raise ConfigError(msg)
    t = rec.time() - rec.t0               # the manifest's times count from the test's first sample
    t_ref = float(ref["t_step_s"])
    height = abs(float(ref["height"]))
    dist = find_excitation(rec.entry, "T1", "step") if rec.kind == "step_disturbance" else None
    t_end = float(dist["t_step_s"]) if dist else math.inf
    window = t < t_end
    target = float(ref["initial"]) + float(ref["height"])
    out: dict[str, Any] = {"test_id": rec.test_id, "kind": rec.kind, "t_step_s": t_ref, "filter_hz": STEP_FILTER_HZ,
                           "signals": {}}
    for name in ("w6", "w1", "w3", "w6_drive"):
        if name not in rec.signals:
            continue
        y = metric_speed(rec.signals[name].values, rec.fs)
        noise = noise_rms(t, y, t_ref)
        band = max(settling_band, NOISE_BAND_FACTOR * noise / height) if height else settling_band
        info = stepinfo(t[window] - t_ref, y[window], settling_band=band,
                        target=target if name in ("w6", "w6_drive") else None)
        out["signals"][name] = {**asdict(info), "noise_rms": noise, "settling_band": band}
    if dist:
        y = metric_speed(rec.signals["w6"].values, rec.fs)
        t_d = float(dist["t_step_s"])
        noise = noise_rms(t, y, t_d)
        band = max(settling_band * height, NOISE_BAND_FACTOR * noise)
        out["disturbance"] = {"t_step_s": t_d, "height": float(dist["height"]), "noise_rms": noise,
                              **asdict(disturbance_info(t - t_d, y, band=band))}
    return out
