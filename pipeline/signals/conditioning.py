"""From raw samples to SI signals on one uniform time base: units, checks, differentiation, resampling.

Pure functions on arrays.  The methods, documented in ``docs/processed-format.md``:

- units: ``SI = unit(raw * scale + offset)``; angles (``rad``, ``deg``, ``counts``) become speeds by the
  central difference ``w[k] = (theta[k+1] - theta[k-1]) / (2 dt)`` on the channel's own grid (exact on a
  ramp; gain sin(w dt)/(w dt), no phase; the end samples take their neighbours');
- jittered stamps are first interpolated (linearly) onto the channel's nominal uniform grid;
- a channel faster than the common base is low-passed and decimated by ``scipy.signal.resample_poly``
  (a zero-phase polyphase FIR, Kaiser window, the ends extended by an odd reflection about their local
  trend so that the filter does not ring at the record's edges), a slower optional one is interpolated
  linearly;
- the base grid spans the overlap of the needed channels at the lowest of their rates.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from fractions import Fraction

import numpy as np
import scipy.signal

from pipeline.errors import SignalError
from pipeline.records import Channel

UNITS: dict[str, tuple[str, float]] = {
    # name: (kind, factor to SI)
    "N*m": ("torque", 1.0), "Nm": ("torque", 1.0), "N m": ("torque", 1.0), "N.m": ("torque", 1.0),
    "rad/s": ("speed", 1.0), "rpm": ("speed", 2.0 * math.pi / 60.0), "deg/s": ("speed", math.pi / 180.0),
    "rad": ("angle", 1.0), "deg": ("angle", math.pi / 180.0), "counts": ("angle", 1.0),
    "-": ("ratio", 1.0), "m/s": ("velocity", 1.0), "km/h": ("velocity", 1.0 / 3.6),
}
SI_UNIT = {"torque": "N*m", "speed": "rad/s", "angle": "rad/s", "ratio": "-", "velocity": "m/s"}


def to_si(values: np.ndarray, unit: str, *, scale: float = 1.0, offset: float = 0.0, ppr: int | None = None,
          quadrature: int = 4, interpolation: int | None = None, where: str = "channel") -> tuple[np.ndarray, str]:
    """Apply scale/offset and the unit; angles stay angles [rad] here.  Returns (values, kind).

    Encoder ``counts`` are ``ppr`` x ``quadrature`` per revolution, or ``ppr`` x ``interpolation`` for a
    sinusoidal encoder read by an interpolator (counts per signal period).

    Parameters
    ----------
    values : (n,) ndarray
        The raw samples.
    unit : str
        Their unit after ``scale`` and ``offset`` (``docs/raw-format.md``: ``N*m``, ``rad/s``, ``rpm``, ``deg``,
        ``counts``, ...).
    scale, offset : float
        raw * scale + offset, before the unit.
    ppr, quadrature, interpolation : int, optional
        An encoder's pulses per revolution, and edges per pulse or an interpolator's counts per period.
    where : str
        The channel, for the error messages.

    Returns
    -------
    values : (n,) ndarray
        In SI: N m, rad/s, rad (an angle), m/s, or as they were (a ratio).
    kind : str
        What the unit measures: ``torque``, ``speed``, ``angle``, ``ratio``, ``velocity``, ... (:data:`UNITS`).
    """
    if unit not in UNITS:
        msg = f"{where}: unknown unit {unit!r}; expected one of {', '.join(UNITS)}"
        raise SignalError(msg)
    kind, factor = UNITS[unit]
    v = np.asarray(values, dtype=np.float64) * scale + offset
    if unit == "counts":
        if not ppr or ppr <= 0:
            msg = f"{where}: unit 'counts' needs 'ppr' (pulses per revolution) > 0"
            raise SignalError(msg)
        if interpolation is not None and (isinstance(interpolation, bool) or not isinstance(interpolation, int)
                                          or interpolation < 1):
            msg = (f"{where}: 'interpolation' (counts per signal period) must be a whole number >= 1, "
                   f"got {interpolation!r}")
            raise SignalError(msg)
        factor = 2.0 * math.pi / (ppr * (interpolation or quadrature))
    return v * factor, kind


#: The largest RMS jitter of a channel's stamps about their straight line, as a fraction of the period.
MAX_JITTER = 0.25
#: How far [ppm] a channel's rate (the slope of its stamps) may lie from a whole number of hertz and still be
#: that nominal rate: a logger's clock offset.  Farther, the measured rate itself is the channel's rate.
RATE_SNAP_PPM = 500.0


@dataclass(frozen=True)
class TimeBase:
    """A channel's time base as its stamps show it.

    Attributes
    ----------
    fs : float
        Nominal rate [Hz]: the measured one snapped to whole hertz within :data:`RATE_SNAP_PPM`.
    fs_measured : float
        The stamps' own rate [Hz]: the slope of a straight line through stamp against sample index.
    ppm : float
        ``(fs_measured / fs - 1) * 1e6``: the logger clock's offset from the nominal rate.
    jitter_rms : float
        RMS deviation of the stamps from that line [s].
    dropped : int
        Samples missing between the first and the last (index gaps of the line).
    longest_gap : int
        The longest run of missing samples.
    """

    fs: float
    fs_measured: float
    ppm: float
    jitter_rms: float
    dropped: int
    longest_gap: int

    def describe(self) -> str:
        """One phrase for the channel's method string.

        Returns
        -------
        str
            The rate [Hz], its offset [ppm], the jitter [us rms] and any dropped samples.
        """
        out = f"{self.fs:g} Hz ({self.ppm:+.1f} ppm, jitter {1e6 * self.jitter_rms:.3g} us rms"
        if self.dropped:
            out += f", {self.dropped} samples dropped, longest gap {self.longest_gap}"
        return out + ")"


def _check_order(t: np.ndarray, where: str) -> np.ndarray:
    if t.size < 2:
        msg = f"{where}: only {t.size} samples (need at least 2)"
        raise SignalError(msg)
    d = np.diff(t)
    if np.any(d < 0):
        k = int(np.argmax(d < 0))
        msg = f"{where}: timestamps go backwards at sample {k + 1} (t = {t[k + 1]:.9f} s after {t[k]:.9f} s)"
        raise SignalError(msg)
    if np.any(d == 0):
        k = int(np.argmax(d == 0))
        msg = f"{where}: duplicated timestamp at sample {k + 1} (t = {t[k]:.9f} s)"
        raise SignalError(msg)
    return d


def time_base(t: np.ndarray, *, where: str, max_gap: float = 5.0) -> TimeBase:
    """The time base of a channel's stamps ``t`` [s]: nominal and measured rate, jitter, drops.

    Each spacing counts as the whole number of median spacings nearest to it (1, or n + 1 across n dropped
    samples), which numbers the stamps; a straight line through stamp against number gives the rate from
    every stamp (the median of jittered spacings is off by ppm, a line is not), and the numbers skipped
    are the dropped samples.

    Parameters
    ----------
    t : (n,) ndarray
        Stamps [s].
    where : str
        The channel, for the error messages.
    max_gap : float
        The longest gap allowed [periods].

    Returns
    -------
    TimeBase
        Nominal and fitted rate [Hz], jitter [fraction of a period], dropped samples.

    Raises
    ------
    SignalError
        Fewer than 2 samples, stamps that go backwards or repeat (with the index), jitter over
        :data:`MAX_JITTER` of the period, or a gap longer than ``max_gap`` periods (with its time and size).
    """
    d = _check_order(t, where)
    dt0 = float(np.median(d))
    steps = np.rint(d / dt0)          # 1 per sample, n + 1 across n dropped ones: robust to the median's error
    k = np.concatenate([[0.0], np.cumsum(steps)])
    if np.any(steps < 1):
        i = int(np.argmax(steps < 1))
        msg = (f"{where}: stamps at {t[i]:.9f} s and {t[i + 1]:.9f} s are closer than half a period "
               f"({dt0:.6g} s): jitter over 50 % of the period")
        raise SignalError(msg)
    kc, tc = k - k.mean(), t - t.mean()
    dt = float(np.dot(kc, tc) / np.dot(kc, kc))
    jitter = float(np.sqrt(np.mean((tc - dt * kc) ** 2)))
    if jitter > MAX_JITTER * dt:
        msg = (f"{where}: the stamps jitter by {1e6 * jitter:.3g} us rms, more than {MAX_JITTER:.0%} of the "
               f"period ({1e6 * dt:.6g} us)")
        raise SignalError(msg)
    gaps = steps - 1
    if np.any(gaps + 1 > max_gap):
        i = int(np.argmax(gaps + 1 > max_gap))
        msg = (f"{where}: gap of {d[i]:.6g} s at t = {t[i]:.6f} s ({int(gaps[i])} samples missing), more than "
               f"{max_gap:g} sample intervals ({dt:.6g} s)")
        raise SignalError(msg)
    fs_m = 1.0 / dt
    fs = float(round(fs_m)) if round(fs_m) > 0 and abs(fs_m - round(fs_m)) <= RATE_SNAP_PPM * 1e-6 * fs_m else fs_m
    return TimeBase(fs=fs, fs_measured=fs_m, ppm=(fs_m / fs - 1.0) * 1e6, jitter_rms=jitter,
                    dropped=int(gaps.sum()), longest_gap=int(gaps.max(initial=0)))


def check_values(t: np.ndarray, v: np.ndarray, *, where: str,
                 valid_range: tuple[float, float] | None = None, finite: bool = True) -> None:
    """Refuse NaN or infinite samples (with ``finite``), and samples at or beyond ``valid_range`` (saturation).

    Parameters
    ----------
    t : (n,) ndarray
        Stamps [s] (to say when a bad sample is).
    v : (n,) ndarray
        Samples.
    where : str
        The channel, for the error messages.
    valid_range : (float, float), optional
        The declared range, in the samples' unit.
    finite : bool
        Whether NaN and infinities are refused.
    """
    bad = ~np.isfinite(v) if finite else np.zeros(0, bool)
    if bad.any():
        k = int(np.argmax(bad))
        msg = f"{where}: {int(bad.sum())} NaN or infinite samples (first at t = {t[k]:.6f} s)"
        raise SignalError(msg)
    if valid_range is not None:
        found = saturation(t, v, valid_range=valid_range)
        if found:
            msg = f"{where}: {found}"
            raise SignalError(msg)


#: A torque meter is taken as saturated at its own extreme when at least this share of its samples holds
#: exactly its largest (or smallest) value, in a run of at least :data:`SATURATION_RUN` samples, while the
#: channel takes at least :data:`SATURATION_LEVELS` distinct values (it moves: not flat, not a two-level
#: quantisation of a quiet signal).  A live meter's noise never holds one code that long.
SATURATION_SHARE = 0.05
SATURATION_RUN = 20
SATURATION_LEVELS = 16


def quantum(v: np.ndarray) -> float:
    """One LSB of quantised samples: the smallest step between their distinct values (0 if not quantised).

    Parameters
    ----------
    v : (n,) ndarray
        Samples.

    Returns
    -------
    float
        The LSB, in the samples' unit.
    """
    u = np.unique(v[np.isfinite(v)])
    if u.size < 2 or u.size > v.size // 2:
        return 0.0
    return float(np.min(np.diff(u)))


def longest_run(mask: np.ndarray) -> tuple[int, int, int]:
    """The longest run of True in ``mask``.

    Parameters
    ----------
    mask : (n,) bool ndarray
        The flags.

    Returns
    -------
    (int, int, int)
        Its length, first index and last index; (0, 0, 0) if none.
    """
    if not mask.any():
        return 0, 0, 0
    edges = np.diff(np.concatenate([[0], mask.view(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    k = int(np.argmax(ends - starts))
    return int(ends[k] - starts[k]), int(starts[k]), int(ends[k] - 1)


def saturation(t: np.ndarray, v: np.ndarray, *, valid_range: tuple[float, float] | None = None,
               resolution: float | None = None, codes: tuple[float, float] | None = None,
               own_extremes: bool = False) -> str | None:
    """Why the samples ``v`` (at times ``t`` [s]) are saturated, or None.

    Saturated are samples at, beyond, or within one LSB of ``valid_range`` (the ADC's or the meter's declared
    range, in the samples' raw unit; the LSB is ``resolution`` when declared, else the samples' own
    quantum); samples at the extreme ``codes`` of an integer ADC's data type; and, with ``own_extremes`` (a
    torque meter), a channel that holds exactly its own largest or smallest value for
    :data:`SATURATION_SHARE` of its samples in a run of :data:`SATURATION_RUN` or more while it moves.
    The reason names the number and share of samples, the level and the time span.  A flat channel (every
    sample equal) is not saturated here: the caller reports it as flat.

    Parameters
    ----------
    t : (n,) ndarray
        Stamps [s].
    v : (n,) ndarray
        Samples, in their raw unit.
    valid_range : (float, float), optional
        The declared range.
    resolution : float, optional
        The declared LSB.
    codes : (float, float), optional
        The smallest and largest code of the integer type the samples were stored in.
    own_extremes : bool
        Also look for a channel held at its own extreme (torque meters).

    Returns
    -------
    str or None
        The reason, or None when nothing is saturated.
    """
    n = v.size
    if n == 0 or np.ptp(v) == 0:
        return None

    def said(mask: np.ndarray, what: str) -> str:
        k = np.flatnonzero(mask)
        return (f"saturated: {k.size} of {n} samples ({100.0 * k.size / n:.3g} %) {what}, between t = "
                f"{t[k[0]]:.6g} s and {t[k[-1]]:.6g} s")

    if valid_range is not None:
        lo, hi = valid_range
        lsb = float(resolution) if resolution else quantum(v)
        slack = lsb + 1e-9 * (hi - lo)           # a code one LSB in, after a scale's rounding
        sat = (v <= lo + slack) | (v >= hi - slack)
        if sat.any():
            return said(sat, f"at or within one LSB ({lsb:.3g}) of the range [{lo:g}, {hi:g}]")
    if codes is not None:
        sat = (v <= codes[0]) | (v >= codes[1])
        if sat.any():
            return said(sat, f"at the extreme codes {codes[0]:g} or {codes[1]:g} of the ADC's data type")
    if own_extremes and n >= SATURATION_RUN:
        for level in (float(np.max(v)), float(np.min(v))):
            at = v == level
            run, a, b = longest_run(at)
            if at.sum() >= SATURATION_SHARE * n and run >= SATURATION_RUN and \
                    np.unique(v).size >= SATURATION_LEVELS:
                return said(at, f"held at the channel's own extreme {level:g} (the longest run {run} samples, "
                                f"t = {t[a]:.6g}-{t[b]:.6g} s): a meter at its full scale")
    return None


def on_grid(t: np.ndarray, tb: TimeBase) -> bool:
    """Whether stamps ``t`` lie within 1 % of a period of the uniform grid from the first at the nominal rate.

    Parameters
    ----------
    t : (n,) ndarray
        Stamps [s].
    tb : TimeBase
        Their time base.

    Returns
    -------
    bool
    """
    dt = 1.0 / tb.fs
    if t.size != round((t[-1] - t[0]) * tb.fs) + 1:
        return False
    return bool(np.max(np.abs(t - (t[0] + np.arange(t.size) * dt))) <= 0.01 * dt)


def regularise(t: np.ndarray, v: np.ndarray, tb: TimeBase, uniform: bool | None = None
               ) -> tuple[float, float, np.ndarray, str]:
    """Samples on a uniform grid at the nominal rate: (t0, fs, values, method).

    Stamps within 1 % of a period of the grid are taken as they are (``uniform``: :func:`on_grid`, computed
    when not given); jittered, drifting or gapped ones are interpolated linearly onto the grid from the
    first stamp.

    Parameters
    ----------
    t : (n,) ndarray
        Stamps [s].
    v : (n,) ndarray
        Samples.
    tb : TimeBase
        Their time base.
    uniform : bool, optional
        Whether the stamps are on the grid already.

    Returns
    -------
    t0 : float
        Time of the first sample [s].
    fs : float
        The rate [Hz].
    values : (m,) ndarray
        On ``t0 + k/fs``.
    method : str
        How, for the channel's provenance.
    """
    if uniform if uniform is not None else on_grid(t, tb):
        return float(t[0]), tb.fs, v, "uniform stamps"
    dt = 1.0 / tb.fs
    n = int(np.floor((t[-1] - t[0]) / dt + 1e-9)) + 1
    g = t[0] + np.arange(n) * dt
    return float(t[0]), tb.fs, np.interp(g, t, v), f"stamps interpolated linearly onto {tb.describe()}"


def differentiate(values: np.ndarray, fs: float) -> np.ndarray:
    """Speed from angle samples [rad] at ``fs`` [Hz] by central differences.

    Speed from angle samples [rad] at ``fs`` [Hz]: central differences, the end samples taking their neighbours' (both
    exact on a ramp).  A one-sided difference at an end would double a counter's quantisation noise there, and a
    decimation filter weighs the first sample fully.

    Parameters
    ----------
    values : (n,) ndarray
        Angles [rad], n >= 2.
    fs : float
        Sample rate [Hz].

    Returns
    -------
    (n,) ndarray
        Speeds [rad/s].
    """
    w = np.gradient(np.asarray(values, dtype=float), 1.0 / fs)
    if w.size >= 3:
        w[0], w[-1] = w[1], w[-2]
    return w


#: The anti-alias FIR of a decimation (see :func:`resample`): Kaiser beta and half length per unit of the
#: larger of the up/down factors.
DECIMATION_BETA = 10.0
DECIMATION_HALF_LENGTH = 20


@functools.lru_cache(maxsize=16)
def decimation_filter(up: int, down: int) -> np.ndarray:
    """The anti-alias FIR that :func:`resample` gives ``scipy.signal.resample_poly`` (gain ``up``).

    Twice scipy's default length (2 * 20 * max(up, down) + 1 taps) and a Kaiser beta of 10 instead of 5:
    for 10 kHz -> 1 kHz the passband is flat to 1e-5 up to 400 Hz (scipy's default ripples by +0.13 % at
    45 Hz, ten standard errors of a good FRF estimate there) and everything above 600 Hz is 110 dB down
    (the default: 55-70 dB), which matters for encoder speeds, whose quantisation noise grows with f^2.

    Parameters
    ----------
    up, down : int
        The rational factor (up < down).

    Returns
    -------
    (2 * 20 * max(up, down) + 1,) ndarray
        The FIR taps.
    """
    m = max(up, down)
    h = scipy.signal.firwin(2 * DECIMATION_HALF_LENGTH * m + 1, 1.0 / m, window=("kaiser", DECIMATION_BETA)) * up
    h.setflags(write=False)                 # cached: one design per ratio, shared by every channel
    return h


def decimate(x: np.ndarray, up: int, down: int) -> np.ndarray:
    """``x`` resampled by up/down (< 1) through :func:`decimation_filter`, zero phase.

    Each end is first extended by the least-squares line through its last two filter reaches of samples,
    with the deviations from that line mirrored (an odd reflection about the line), so that the FIR
    neither rings at the record's edges nor carries the noise of a single end sample into them (scipy's
    ``padtype="line"`` extends the line through the first and last samples, and an encoder speed's
    samples carry up to a count per sample interval of quantisation noise each).  A record shorter than
    that uses scipy's padding.

    Parameters
    ----------
    x : (n,) ndarray
        Samples.
    up, down : int
        The factor (up < down).

    Returns
    -------
    (ceil(n * up / down),) ndarray
    """
    x = np.asarray(x, dtype=float)
    h = decimation_filter(up, down)
    reach = (h.size // 2) // up + 1                     # input samples the filter reaches either side
    pad = down * -(-reach // down)                      # a whole number of output samples
    if x.size < 2 * pad + 1:                            # too short to extend: scipy's own padding
        return scipy.signal.resample_poly(x, up, down, window=h, padtype="line")
    k = 2 * pad
    j = np.arange(1, pad + 1, dtype=float)
    i = np.arange(k, dtype=float)
    lead_fit, tail_fit = np.polyfit(i, x[:k], 1), np.polyfit(i, x[-k:], 1)
    # odd reflection about the local line: the line continues, the deviations from it mirror with a
    # change of sign, so that differenced quantisation noise still cancels across the junction
    head = x[1 : pad + 1] - np.polyval(lead_fit, j)
    back = x[-pad - 1 : -1][::-1] - np.polyval(tail_fit, k - 1 - j)
    lead = (np.polyval(lead_fit, -j) - head)[::-1]
    tail = np.polyval(tail_fit, k - 1 + j) - back
    y = scipy.signal.resample_poly(np.concatenate([lead, x, tail]), up, down, window=h, padtype="line")
    cut = pad * up // down
    return y[cut : y.size - cut]


def resample(ch: Channel, fs: float, t0: float, n: int) -> Channel:
    """Bring a channel onto the base grid ``t0 + k/fs`` (k < n).

    Parameters
    ----------
    ch : Channel
        A channel on its own uniform grid.
    fs : float
        The base rate [Hz].
    t0 : float
        The base's first time [s].
    n : int
        Its samples.

    Returns
    -------
    Channel
        On the base grid; its method says how it got there.
    """
    x, src_fs, method = ch.values, ch.fs, ch.method
    if abs(src_fs - fs) > 1e-9 * fs:
        ratio = Fraction(fs / src_fs).limit_denominator(1000)
        if src_fs > fs:
            if abs(float(ratio) - fs / src_fs) > 1e-9:
                source = ch.method.split(":")[0]
                msg = (f"channel {ch.name!r} ({source}): cannot resample {src_fs:g} Hz to {fs:g} Hz (no small "
                       "rational ratio)")
                raise SignalError(msg)
            x = decimate(x, ratio.numerator, ratio.denominator)
            method += (f"; anti-alias FIR ({decimation_filter(ratio.numerator, ratio.denominator).size} taps, "
                       f"Kaiser beta {DECIMATION_BETA:g}) + decimation {src_fs:g} -> {fs:g} Hz (resample_poly, "
                       "ends extended along their local trend)")
            src_fs = fs
        else:
            method += f"; linear interpolation {src_fs:g} -> {fs:g} Hz"
    t_src = ch.t0 + np.arange(x.size) / src_fs
    t = t0 + np.arange(n) / fs
    if src_fs == fs and abs((t0 - ch.t0) * fs - round((t0 - ch.t0) * fs)) < 1e-6:
        k = round((t0 - ch.t0) * fs)
        y = x[k : k + n]
    else:
        y = np.interp(t, t_src, x)
    if y.size != n:
        msg = f"channel {ch.name!r}: does not cover the common time base"
        raise SignalError(msg)
    return Channel(ch.name, t0, fs, y, ch.unit, method)


def common_base(channels: list[Channel]) -> tuple[float, float, int]:
    """(t0, fs, n) of the base grid: the overlap of the channels at the lowest of their rates.

    Parameters
    ----------
    channels : list of Channel
        The channels the test's kind needs.

    Returns
    -------
    t0 : float
        [s]
    fs : float
        [Hz]
    n : int
        Samples.
    """
    fs = min(c.fs for c in channels)
    start = max(c.t0 for c in channels)
    end = min(c.t0 + (c.values.size - 1) / c.fs for c in channels)
    if end <= start:
        msg = "the channels of the test do not overlap in time"
        raise SignalError(msg)
    # start on a sample of the slowest channel
    slow = min(channels, key=lambda c: c.fs)
    k0 = math.ceil((start - slow.t0) * fs - 1e-9)
    t0 = slow.t0 + k0 / fs
    n = math.floor((end - t0) * fs + 1e-9) + 1
    # decimation filters ring at the ends: drop nothing, but callers see the edges in the method string
    return t0, fs, n
