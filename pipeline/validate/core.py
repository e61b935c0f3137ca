"""Measured against modelled: FRF errors, Table 2 metrics of a measured FRF, torque sign inversions.

Pure functions on arrays (no files): the ``validate`` stage loads, calls these and saves.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pipeline.errors import ParameterError

_HALF_POWER = 1.0 / math.sqrt(2.0)


@dataclass(frozen=True, eq=False)
class FrfError:
    """Error of a measured FRF against the model, ``measured / model``, over the bins given.

    ``mag_db_worst`` and ``phase_deg_worst`` are the signed errors of largest size [dB, deg] and
    ``f_mag_worst_hz``, ``f_phase_worst_hz`` where they occur; the RMS values are over the bins.
    """

    bins: int
    mag_db: np.ndarray
    phase_deg: np.ndarray
    mag_db_worst: float
    mag_db_rms: float
    f_mag_worst_hz: float
    phase_deg_worst: float
    phase_deg_rms: float
    f_phase_worst_hz: float

    def summary(self) -> dict[str, float | int]:
        """The scalar fields, for tables."""
        return {"bins": self.bins, "mag_db_worst": self.mag_db_worst, "mag_db_rms": self.mag_db_rms,
                "f_mag_worst_hz": self.f_mag_worst_hz, "phase_deg_worst": self.phase_deg_worst,
                "phase_deg_rms": self.phase_deg_rms, "f_phase_worst_hz": self.f_phase_worst_hz}


def frf_error(freq: np.ndarray, measured: np.ndarray, model: np.ndarray) -> FrfError:
    """Magnitude error 20 log10 |Hm/H| [dB] and phase error angle(Hm/H) [deg, in (-180, 180]].

    Raises
    ------
    ParameterError
        No bins, or arrays of different lengths.
    """
    freq, measured, model = (np.asarray(a) for a in (freq, measured, model))
    if not (freq.shape == measured.shape == model.shape) or freq.ndim != 1:
        msg = f"frf_error: freq, measured and model must be 1-D of one length, got {freq.shape}, " \
              f"{measured.shape}, {model.shape}"
        raise ParameterError(msg)
    if freq.size == 0:
        msg = "frf_error: no bins to compare (an empty validity band)"
        raise ParameterError(msg)
    r = measured / model
    mag = 20.0 * np.log10(np.abs(r))
    ph = np.degrees(np.angle(r))
    i, j = int(np.argmax(np.abs(mag))), int(np.argmax(np.abs(ph)))
    return FrfError(bins=int(freq.size), mag_db=mag, phase_deg=ph,
                    mag_db_worst=float(mag[i]), mag_db_rms=float(np.sqrt(np.mean(mag**2))),
                    f_mag_worst_hz=float(freq[i]), phase_deg_worst=float(ph[j]),
                    phase_deg_rms=float(np.sqrt(np.mean(ph**2))), f_phase_worst_hz=float(freq[j]))


@dataclass(frozen=True)
class MeasuredMetric:
    """A Table 2 metric read off a measured FRF, or why it cannot be (``value`` None)."""

    value: float | None
    note: str


def _crossing(f: np.ndarray, mag: np.ndarray, i: int, level: float) -> float:
    """The frequency between bins i and i+1 where |H| crosses ``level`` (linear in log f and dB)."""
    a, b = 20 * np.log10(mag[i]), 20 * np.log10(mag[i + 1])
    c = 20 * math.log10(level)
    s = (c - a) / (b - a) if b != a else 0.5
    return float(np.exp(np.log(f[i]) + s * (np.log(f[i + 1]) - np.log(f[i]))))


def _interior_peak(f: np.ndarray, mag: np.ndarray, model_peak_hz: float | None = None
                   ) -> tuple[int | None, str]:
    if model_peak_hz is not None and not f[0] <= model_peak_hz <= f[-1]:
        return None, (f"the model's peak ({model_peak_hz:.4g} Hz) lies outside the valid band ({f[0]:.4g}-"
                      f"{f[-1]:.4g} Hz): a maximum inside it is not the curve's peak")
    i = int(np.argmax(mag))
    if i in (0, mag.size - 1):
        side = "lower" if i == 0 else "upper"
        return None, f"the largest value lies at the {side} edge of the valid band ({f[i]:.4g} Hz)"
    return i, f"peak at {f[i]:.4g} Hz"


def measured_metrics(name: str, freq: np.ndarray, H: np.ndarray, model_peak_hz: float | None = None
                     ) -> dict[str, MeasuredMetric]:
    """Table 2 metrics of a measured ``G6_RST`` or ``G6_DR`` over its valid bins (increasing ``freq`` [Hz]).

    A metric is read only where the band holds it: a peak must be an interior maximum, a crossing must
    lie between two bins.  Crossings are interpolated linearly in log frequency and dB between bins.
    The definitions are those of :mod:`pipeline.model.requirements`.  ``model_peak_hz``: where the model's
    curve has its (global) peak [Hz]; a band that does not hold it gives no peak, since a local maximum
    inside the band (a resonance above the main peak) is not the curve's peak.
    """
    f = np.asarray(freq, dtype=float)
    mag = np.abs(np.asarray(H))
    if f.size < 3:
        return {}
    out: dict[str, MeasuredMetric] = {}
    if name == "G6_RST":
        i, note = _interior_peak(f, mag, model_peak_hz)
        out["G6_RST_peak"] = MeasuredMetric(float(mag[i]) if i is not None else None, note)
        below = np.flatnonzero(mag < _HALF_POWER)
        if mag[0] < _HALF_POWER:
            out["G6_RST_bandwidth_hz"] = MeasuredMetric(None, f"|G| is below -3 dB at the band's start ({f[0]:.4g} Hz)")
        elif below.size == 0:
            out["G6_RST_bandwidth_hz"] = MeasuredMetric(
                None, f"|G| stays above -3 dB up to the band's end ({f[-1]:.4g} Hz)")
        else:
            out["G6_RST_bandwidth_hz"] = MeasuredMetric(_crossing(f, mag, int(below[0]) - 1, _HALF_POWER),
                                                        "first -3 dB crossing")
    elif name == "G6_DR":
        i, note = _interior_peak(f, mag, model_peak_hz)
        out["G6_DR_peak"] = MeasuredMetric(float(mag[i]) if i is not None else None, note)
        if i is None:
            for k in ("G6_DR_band_low_hz", "G6_DR_band_high_hz", "G6_DR_band_width_hz"):
                out[k] = MeasuredMetric(None, "no interior peak")
            return out
        level = mag[i] * _HALF_POWER
        left = np.flatnonzero(mag[:i] < level)
        right = np.flatnonzero(mag[i + 1:] < level) + i + 1
        lo = _crossing(f, mag, int(left[-1]), level) if left.size else None
        hi = _crossing(f, mag, int(right[0]) - 1, level) if right.size else None
        out["G6_DR_band_low_hz"] = MeasuredMetric(lo, "half-power crossing" if lo else
                                                  f"|G| stays above half power down to {f[0]:.4g} Hz")
        out["G6_DR_band_high_hz"] = MeasuredMetric(hi, "half-power crossing" if hi else
                                                   f"|G| stays above half power up to {f[-1]:.4g} Hz")
        out["G6_DR_band_width_hz"] = MeasuredMetric(hi - lo if lo and hi else None,
                                                    "between the half-power crossings" if lo and hi else
                                                    "a half-power crossing lies outside the valid band")
    return out


@dataclass(frozen=True, eq=False)
class SignInversions:
    """Where a torque changes sign, and its extremes.

    Where a torque changes sign (with hysteresis ``level`` [N m]): the times [s] of each change and the extremes [N
    m].
    """

    times: np.ndarray
    minimum: float
    maximum: float
    level: float

    @property
    def count(self) -> int:
        """Number of sign changes."""
        return int(self.times.size)


def sign_inversions(t: np.ndarray, x: np.ndarray, *, rel_level: float = 0.02) -> SignInversions:
    """Sign changes of a torque ``x`` [N m] at times ``t`` [s].

    A change counts when ``x`` passes from above ``+level`` to below ``-level`` or back, with
    ``level = rel_level * max|x|``, so that noise around zero is not counted as many changes.
    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    if x.size == 0:
        return SignInversions(np.zeros(0), 0.0, 0.0, 0.0)
    level = rel_level * float(np.max(np.abs(x)))
    s = np.sign(x) * (np.abs(x) > level)
    keep = np.flatnonzero(s != 0)
    changed = keep[1:][s[keep[1:]] != s[keep[:-1]]]
    return SignInversions(times=t[changed], minimum=float(x.min()), maximum=float(x.max()), level=level)


def near_times(t: np.ndarray, times: np.ndarray, window_s: float) -> np.ndarray:
    """Mask of the samples ``t`` within ``window_s`` [s] of any of ``times``."""
    marks = np.zeros(t.size + 1, int)
    np.add.at(marks, np.searchsorted(t, times - window_s), 1)
    np.add.at(marks, np.searchsorted(t, times + window_s), -1)
    return np.cumsum(marks[:-1]) > 0


def impact_ratio(t: np.ndarray, residual: np.ndarray, times: np.ndarray, *, window_s: float = 0.03) -> float:
    """Largest |residual| within ``window_s`` of ``times`` over the RMS residual elsewhere.

    With the residual of a measured torque against the linear model and the times where the MT torque
    changes sign, teeth that cross a backlash and hit the other flank leave peaks the model does not have
    (Fig. 27): about 8 with a 5 mrad clearance in the synthetic step tests, about 1 without one.
    """
    r = np.abs(np.asarray(residual, dtype=float))
    if not np.size(times):
        return 0.0
    near = near_times(np.asarray(t, dtype=float), np.asarray(times, dtype=float), window_s)
    if not near.any() or near.all():
        return 0.0
    scale = rms(r[~near])
    return float(r[near].max() / scale) if scale > 0 else 0.0


#: An impact ratio above this marks impact peaks.
IMPACT_RATIO = 3.0


def rms(x: np.ndarray) -> float:
    """Root mean square."""
    return float(np.sqrt(np.mean(np.square(x))))
