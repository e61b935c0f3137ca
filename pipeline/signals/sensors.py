"""Sensor and logger models of the bench (Sect. 2.1): encoders, torque meters, drive speed signals.

All random effects draw from a ``numpy.random.Generator`` passed in, so a seed fixes every sample.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import scipy.signal

from pipeline.errors import ParameterError


@dataclass(frozen=True, slots=True)
class Encoder:
    """An incremental encoder, square-wave or sinusoidal.

    An incremental encoder: ``ppr`` pulses (signal periods) per revolution, counted with ``quadrature`` edges per
    pulse (a square-wave, TTL encoder), or, for a sinusoidal (1 Vpp) encoder read by an interpolator,
    ``interpolation`` counts per signal period (then ``quadrature`` does not apply).  ``phase`` [counts, 0-1]:
    how far past a count's edge the shaft stood when the counter was zeroed (an arbitrary angle on a real
    bench; it decides which samples a count's quantization falls on).
    """

    name: str
    ppr: int
    quadrature: int = 4
    interpolation: int | None = None
    phase: float = 0.0

    @property
    def counts_per_rev(self) -> int:
        """Counts per revolution: ppr x interpolation, else ppr x quadrature."""
        return self.ppr * (self.interpolation or self.quadrature)

    def counts(self, theta: np.ndarray) -> np.ndarray:
        """Counter value (int64) for angles ``theta`` [rad], zeroed at the first sample.

        Parameters
        ----------
        theta : (n,) ndarray
            Angles [rad].

        Returns
        -------
        (n,) int64 ndarray
        """
        theta = np.asarray(theta, dtype=float)
        x = (theta - theta[0]) * (self.counts_per_rev / (2.0 * np.pi)) + self.phase
        return (np.floor(x + 1e-9) - np.floor(self.phase + 1e-9)).astype(np.int64)

    def resolution(self, window: float) -> float:
        """Speed resolution [rad/s] of a count difference over ``window`` [s].

        Parameters
        ----------
        window : float
            The counting window [s].

        Returns
        -------
        float
            [rad/s]
        """
        return 2.0 * np.pi / (self.counts_per_rev * window)


#: The bench's encoders (Sect. 2.1): M1, M2 and the DCT differential.  EM1 and EM2 are the drives' own
#: encoders, counted in quadrature.  ED is the measuring encoder: 9600 signal periods, read through a x64
#: interpolator.  The paper measures theta3/T6 well "in the whole frequency range, thanks to ... the high
#: encoder resolution", beyond 150 Hz (Sect. 3.3, Fig. 16).  9600 periods counted in quadrature at 10 kHz
#: cannot give that: the quantisation noise of their 38400 counts/rev alone ends the band of every
#: estimator near 70 Hz on the default chirp (measured with the local polynomial method, 2 % standard error).
EM1 = Encoder("EM1", 1024)
EM2 = Encoder("EM2", 4096)
ED = Encoder("ED", 9600, interpolation=64)


def speed_from_counts(counts: np.ndarray, counts_per_rev: int, dt: float, window: int) -> np.ndarray:
    """Speed [rad/s] as a drive computes it: counts advanced over the last ``window`` samples (M-method).

    The first ``window`` samples use the counts since the start.  The result is a staircase of multiples
    of 2 pi / (counts_per_rev * window * dt).

    Parameters
    ----------
    counts : (n,) int ndarray
        Counter values.
    counts_per_rev : int
        Counts per revolution.
    dt : float
        Sample interval [s].
    window : int
        Samples counted over.

    Returns
    -------
    (n,) ndarray
        [rad/s]
    """
    c = np.asarray(counts, dtype=np.int64)
    if window < 1:
        msg = f"window: expected >= 1 sample, got {window}"
        raise ParameterError(msg)
    past = np.concatenate([np.full(window, c[0]), c[:-window]])
    steps = np.minimum(np.arange(c.size), window)
    steps[0] = 1
    return (c - past) * (2.0 * np.pi / counts_per_rev) / (np.maximum(steps, 1) * dt)


@dataclass(frozen=True, slots=True)
class TorqueMeter:
    """A torque meter: first-order bandwidth [Hz], white noise [N m rms], output resolution [N m].

    ``full_scale_nm``: the ADC's range is [-full_scale, full_scale - resolution] [N m] (a two's-complement
    converter's codes); a torque beyond it reads as the extreme code (None: unbounded).
    """

    name: str
    bandwidth_hz: float
    noise_rms: float
    resolution: float
    full_scale_nm: float | None = None

    def measure(self, torque: np.ndarray, dt: float, rng: np.random.Generator) -> np.ndarray:
        """Measured torque [N m] for a torque held over each interval ``dt`` [s] (the simulation's inputs).

        The first-order meter's response at the sample instants is exact for a held input:
        y[k] = a y[k-1] + (1 - a) x[k-1], a = exp(-2 pi fc dt), so its FRF is the continuous meter's times
        the hold's, as for every other measured signal.  (Driven by x[k] instead it would lead by one
        sample, 1.8 deg at 50 Hz at 10 kHz.)

        Parameters
        ----------
        torque : (n,) ndarray
            The true torque [N m], held over each interval.
        dt : float
            Sample interval [s].
        rng : numpy.random.Generator
            For the meter's white noise.

        Returns
        -------
        (n,) ndarray
            [N m]
        """
        x = np.asarray(torque, dtype=float)
        a = np.exp(-2.0 * np.pi * self.bandwidth_hz * dt)
        y = scipy.signal.lfilter([0.0, 1.0 - a], [1.0, -a], x - x[0]) + x[0]
        y = y + self.noise_rms * rng.standard_normal(x.size)
        y = np.round(y / self.resolution) * self.resolution
        if self.full_scale_nm is not None:
            y = np.clip(y, -self.full_scale_nm, self.full_scale_nm - self.resolution)
        return y


#: T1 (3 kHz, Sect. 2.1) and T2, on ADCs of 500 and 5000 N m full scale (M1's torque stays below 250 N m in
#: every programme; M2's holds the bench against it through the gears, up to some 2000 N m in first gear).
T1_METER = TorqueMeter("T1", 3000.0, 0.02, 0.01, 500.0)
T2_METER = TorqueMeter("T2", 1000.0, 0.05, 0.01, 5000.0)


@dataclass(frozen=True, slots=True)
class Sensors:
    """The bench's sensors, by the signal each measures.

    The torque meters on M1 (``T1``) and M2 (``T6``, the meter named T2) and the encoders of M1 (``w1``),
    the DCT differential (``w3``) and M2 (``w6``).
    """

    t1: TorqueMeter = T1_METER
    t6: TorqueMeter = T2_METER
    em1: Encoder = EM1
    ed: Encoder = ED
    em2: Encoder = EM2

    def torque_meter(self, signal: str) -> TorqueMeter:
        """The meter of ``T1`` or ``T6``.

        Parameters
        ----------
        signal : {"T1", "T6"}
            The torque.

        Returns
        -------
        TorqueMeter
        """
        return {"T1": self.t1, "T6": self.t6}[signal]

    def encoder(self, signal: str) -> Encoder:
        """The encoder of ``w1``, ``w3`` or ``w6``.

        Parameters
        ----------
        signal : {"w1", "w3", "w6"}
            The speed.

        Returns
        -------
        Encoder
        """
        return {"w1": self.em1, "w3": self.ed, "w6": self.em2}[signal]

    def with_noise(self, **values: float) -> Sensors:
        """These sensors with other noise levels.

        ``T1``/``T6``: a meter's white noise [N m rms]; ``w1``/``w3``/``w6``: an encoder's pulses (signal
        periods) per revolution, counted as before (quadrature or interpolator).

        Parameters
        ----------
        **values : float
            Signal -> its noise level.

        Returns
        -------
        Sensors
        """
        out = self
        for key, v in values.items():
            if key in ("T1", "T6"):
                if not v >= 0:
                    msg = f"noise {key}: expected a torque noise >= 0 N m rms, got {v}"
                    raise ParameterError(msg)
                meter = replace(out.torque_meter(key), noise_rms=float(v))
                out = replace(out, t1=meter) if key == "T1" else replace(out, t6=meter)
            elif key in ("w1", "w3", "w6"):
                if not (v >= 1 and float(v).is_integer()):
                    msg = f"noise {key}: expected a whole number of encoder pulses per revolution >= 1, got {v}"
                    raise ParameterError(msg)
                enc = replace(out.encoder(key), ppr=int(v))
                out = (replace(out, em1=enc) if key == "w1" else replace(out, ed=enc) if key == "w3"
                       else replace(out, em2=enc))
            else:
                msg = f"noise: unknown signal {key!r} (expected T1, T6, w1, w3 or w6)"
                raise ParameterError(msg)
        return out

    def with_full_scale(self, **values: float) -> Sensors:
        """These sensors with other torque-meter ranges.

        Parameters
        ----------
        **values : float
            ``T1``/``T6`` -> that meter's full scale [N m] (> 0).

        Returns
        -------
        Sensors
        """
        out = self
        for key, v in values.items():
            if key not in ("T1", "T6"):
                msg = f"full scale: unknown torque meter {key!r} (expected T1 or T6)"
                raise ParameterError(msg)
            meter = out.torque_meter(key)
            if isinstance(v, bool) or not isinstance(v, int | float) or not v > 2 * meter.resolution \
                    or not np.isfinite(v):
                msg = f"full scale {key}: expected a range > {2 * meter.resolution:g} N m, got {v!r}"
                raise ParameterError(msg)
            meter = replace(meter, full_scale_nm=float(v))
            out = replace(out, t1=meter) if key == "T1" else replace(out, t6=meter)
        return out


#: The bench's sensors (Sect. 2.1).
BENCH_SENSORS = Sensors()


def arrival_times_ns(t_ns: np.ndarray, jitter_ns: float, rng: np.random.Generator) -> np.ndarray:
    """Logger arrival stamps [ns]: true times plus a non-negative latency jitter, kept strictly increasing.

    Parameters
    ----------
    t_ns : (n,) int ndarray
        True sample times [ns].
    jitter_ns : float
        RMS latency [ns].
    rng : numpy.random.Generator
        The noise.

    Returns
    -------
    (n,) int64 ndarray
        [ns]
    """
    t_ns = np.asarray(t_ns, dtype=np.int64)
    lat = np.abs(rng.normal(0.0, jitter_ns, t_ns.size)).astype(np.int64) if jitter_ns > 0 else 0
    out = t_ns + lat
    # a logger never stamps two messages of one channel out of order: y[k] = max(out[k], y[k-1] + 1)
    k = np.arange(out.size, dtype=np.int64)
    return np.maximum.accumulate(out - k) + k


def drop_mask(n: int, fraction: float, rng: np.random.Generator) -> np.ndarray:
    """Boolean mask of the samples kept when ``fraction`` of them are dropped at random.

    Parameters
    ----------
    n : int
        Samples.
    fraction : float
        The share dropped, in [0, 1).
    rng : numpy.random.Generator
        The draws.

    Returns
    -------
    (n,) bool ndarray
        True where kept.
    """
    if not 0.0 <= fraction < 1.0:
        msg = f"drop fraction: expected 0 <= f < 1, got {fraction}"
        raise ParameterError(msg)
    if fraction == 0.0:
        return np.ones(n, dtype=bool)
    return rng.random(n) >= fraction
