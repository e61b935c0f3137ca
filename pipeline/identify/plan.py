"""Test design: which chirp tests identify which damping coefficients, and how well, before the bench is booked.

For a candidate test (a chirp kind on a gear pair, with its band, amplitude, duration and preload) the
plan predicts what the FRF stage will estimate and the fit will do with it:

- the test simulated without noise (:func:`noise_free`): the coherence the Welch estimator itself
  leaves, the input's Welch PSD (the chirp's law, a(f)^2 / (2 f ln(f1/f0)) for a log sweep
  (:func:`chirp_psd`), does not hold at the band's top, swept under the last segments' taper), and each
  encoder counter's error, counted and differentiated as ingest does: its PSD and the log error it
  leaves in the H1 estimate (not white noise: on a near-steady shaft it is a sawtooth of the angle);
- a torque meter's white noise and resolution, 2 (sigma^2 + r^2/12) / fs;
- the coherence gamma^2 = gamma^2_est x Suu/(Suu + Smm) x |H|^2 Suu / (|H|^2 Suu + Snn + Scounter), its
  valid bins by the FRF stage's own rule (:func:`~pipeline.signals.spectral.validity_band`);
- the variance of each bin's log-FRF error: (1 - gamma^2) / (2 gamma^2 K_eff) for the white noise, with
  K_eff the Welch segments' equivalent independent count under the window's overlap, plus the counter's
  simulated error, smoothed (:func:`counter_variance`);
- the Fisher information of the fit's weighted residuals over those bins, J'J with J the fit's own
  Jacobian (:class:`~pipeline.identify.fit.Objective`), and the fit's covariance of the log parameters
  with the residual variance and correlation along frequency it will see (from a realisation);
- identifiability by the fit's own rules (sensitivity, interval factor, and the profile's cost rise at a
  tenfold change: exact in the coefficient, the others refitted linearly), and no coefficient whose
  effect another repeats on every planned FRF.

The plan is then chosen greedily (each step adds the candidate that identifies the most coefficients,
then narrows their intervals the most), within a time budget and a number of gear pairs.  A coefficient
no candidate identifies gets a reason: the coefficient whose effect on every planned FRF it repeats
(the pair that acts on the same inertia), or how little a tenfold change of it moves the FRFs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import scipy.signal

from pipeline.errors import ParameterError
from pipeline.identify.fit import (
    LOWER_BOUND,
    MAX_INTERVAL_FACTOR,
    PROFILE_THRESHOLD,
    SENSITIVITY_FLOOR,
    Z95,
    FitData,
    Objective,
    _weights,
    correlated_meat,
)
from pipeline.model.drive import IDEAL, Drive
from pipeline.model.params import DAMPING_KEYS, TABLE3, BenchParameters, Gains, GearPair
from pipeline.model.responses import CHIRP_FRFS, model_response, mt_torque_response, mt_torque_row
from pipeline.model.statespace import closed_loop
from pipeline.signals.benchtest import steady_state
from pipeline.signals.disturbance import ProcessNoise
from pipeline.signals.excitation import LogChirp
from pipeline.signals.sensors import BENCH_SENSORS, Sensors
from pipeline.signals.spectral import band_bins, default_nperseg, validity_band
from pipeline.synth import (
    DEFAULT_CHIRPS,
    DEFAULT_OMEGA6,
    DEFAULT_PRELOAD_T1,
    TestSpec,
    chirp_test,
    simulate_spec,
)

#: Chirp kinds a plan chooses from (each one's excited signal is its FRFs' input, :data:`CHIRP_FRFS`).
PLAN_KINDS: tuple[str, ...] = tuple(DEFAULT_CHIRPS)
#: The MT torque's oscillation a closed-loop chirp may reach, as a fraction of its mean (one-signed: no backlash
#: impact).  A planned test's chirp, M2 mean speed and least M1 preload are the default programme's
#: (:data:`pipeline.synth.DEFAULT_CHIRPS`, ``DEFAULT_OMEGA6``, ``DEFAULT_PRELOAD_T1``).
MT_MARGIN = 0.5
#: The FRF stage's defaults the prediction follows: coherence threshold and Welch overlap (Hann window).
COHERENCE_THRESHOLD = 0.9
OVERLAP = 0.75


@dataclass(frozen=True)
class Candidate:
    """One test a plan may hold: a chirp ``kind`` on ``gears`` (excitation in SI: N m or rad/s; times in s)."""

    kind: str
    gears: GearPair
    duration_s: float = 60.0
    f0_hz: float = 0.0
    f1_hz: float = 0.0
    amplitude: float = 0.0
    preload_T1: float = DEFAULT_PRELOAD_T1
    gains: Gains | None = None
    omega6: float = DEFAULT_OMEGA6
    #: the drive a closed-loop test runs through (:mod:`pipeline.model.drive`; an open-loop test has none)
    drive: Drive = IDEAL

    def __post_init__(self) -> None:
        """Fill the default chirp of the kind; check the values."""
        if self.kind not in PLAN_KINDS:
            msg = f"test kind {self.kind!r}: a plan holds {', '.join(PLAN_KINDS)}"
            raise ParameterError(msg)
        f0, f1, amp = DEFAULT_CHIRPS[self.kind]
        for key, default in (("f0_hz", f0), ("f1_hz", f1), ("amplitude", amp)):
            if not getattr(self, key):
                object.__setattr__(self, key, default)
        if self.gains is None and CHIRP_FRFS[self.kind].loop == "closed":
            object.__setattr__(self, "gains", TABLE3)
        if not (0 < self.f0_hz < self.f1_hz and self.amplitude > 0 and self.duration_s > 0):
            msg = (f"test {self.id}: expected 0 < f0 < f1, an amplitude > 0 and a duration > 0 s, got "
                   f"{self.f0_hz:g}-{self.f1_hz:g} Hz, {self.amplitude:g}, {self.duration_s:g} s")
            raise ParameterError(msg)

    @property
    def id(self) -> str:
        """``kind_g1_g2``, e.g. ``ol_chirp_3_4``."""
        return f"{self.kind}_{self.gears.g1}_{self.gears.g2}"

    @property
    def loop(self) -> str:
        """``open`` or ``closed``."""
        return CHIRP_FRFS[self.kind].loop

    @property
    def input(self) -> str:
        """The excited signal: ``T6``, ``w_ref`` or ``T1``."""
        return CHIRP_FRFS[self.kind].input


def mt_torque_swing(params: BenchParameters, c: Candidate) -> float:
    """The largest MT torque amplitude [N m] of the chirp over its band (the FRF's peak within +-10 %).

    Parameters
    ----------
    params : BenchParameters
        The bench.
    c : Candidate
        The candidate test.

    Returns
    -------
    float
        [N m]
    """
    fine = np.geomspace(c.f0_hz / 1.1, c.f1_hz * 1.1, 2000)
    H = mt_torque_response(params, c.loop, c.input, c.gears, c.gains, fine, c.drive)
    return float(c.amplitude * np.max(np.abs(H)))


def mt_torque_mean(params: BenchParameters, c: Candidate, preload_T1: float) -> float:
    """The MT stage's mean torque [N m] at M2 speed ``c.omega6`` with M1's ``preload_T1`` (closed loop).

    Parameters
    ----------
    params : BenchParameters
        The bench.
    c : Candidate
        The candidate test.
    preload_T1 : float
        [N m]

    Returns
    -------
    float
        [N m]
    """
    if c.gains is None:
        msg = f"test {c.id}: a closed-loop test needs gains"
        raise ParameterError(msg)
    if c.drive.sampled:                       # the sampled loop's steady motion (pipeline.model.sampled)
        from pipeline.model.sampled import discrete_loop, ramp_inputs, steady_motion

        loop = discrete_loop(params, c.gears, c.gains, c.drive)
        x0 = (loop.C[0] @ steady_motion(loop, *ramp_inputs(loop, c.omega6, np.array([preload_T1]))))[:12]
        return float(mt_torque_row(params, c.gears, 12) @ x0)
    sys = closed_loop(params, c.gears, c.gains, drive=c.drive)
    x0, _ = steady_state(sys.A, sys.B, np.array([preload_T1, 0.0, c.omega6, 0.0]), np.array([0.0, c.omega6, 0, 0]))
    return float(mt_torque_row(params, c.gears, sys.A.shape[0]) @ x0)


def required_preload(params: BenchParameters, c: Candidate, swing: float) -> float:
    """M1's preload [N m] that keeps the MT torque one-signed with :data:`MT_MARGIN` (at least ``c.preload_T1``).

    The open-loop torque chirp keeps it by its amplitude profile instead (:func:`pipeline.synth.shaped_profile`).
    A closed-loop chirp's MT torque swings by ``swing`` (:func:`mt_torque_swing`); its mean is affine in the
    preload.

    Parameters
    ----------
    params : BenchParameters
        The bench.
    c : Candidate
        The candidate test.
    swing : float
        Its MT torque swing [N m].

    Returns
    -------
    float
        [N m]
    """
    if c.loop == "open":
        return c.preload_T1
    m0, m1 = mt_torque_mean(params, c, 0.0), mt_torque_mean(params, c, 1.0)
    slope = m1 - m0
    need = (swing / MT_MARGIN * np.sign(slope) - m0) / slope if slope else math.inf
    return float(max(c.preload_T1, math.ceil(need)))


def planned_spec(params: BenchParameters, c: Candidate) -> TestSpec:
    """The test of a candidate as the synthetic campaign runs it (:func:`pipeline.synth.chirp_test`).

    Parameters
    ----------
    params : BenchParameters
        The bench.
    c : Candidate
        The candidate test.

    Returns
    -------
    TestSpec
    """
    return chirp_test(params, c.id, c.kind, c.gears, c.duration_s, f0=c.f0_hz, f1=c.f1_hz, amplitude=c.amplitude,
                      omega6=c.omega6, preload_T1=c.preload_T1, gains=c.gains or TABLE3,
                      notes=f"planned {c.kind} on {c.gears.g1}:{c.gears.g2}")


@dataclass(frozen=True)
class NoiseModel:
    """The sensors, the logger's rates and the motors' unmeasured torques that set each channel's noise spectrum.

    ``process``: the unmeasured torques (:mod:`pipeline.signals.disturbance`; by default those ``synth``
    simulates), seen on the speeds through the loop (:func:`process_psd`).
    """

    sensors: Sensors = BENCH_SENSORS
    daq_rate_hz: float = 10_000.0
    drive_rate_hz: float = 1_000.0
    process: ProcessNoise = field(default_factory=ProcessNoise)

    def record_rate(self, kind: str) -> float:
        """The record's rate [Hz]: the lowest of its channels' (a speed reference logged by the drive).

        Parameters
        ----------
        kind : str
            The test's kind.

        Returns
        -------
        float
            [Hz]
        """
        return self.drive_rate_hz if kind == "rst_chirp" else self.daq_rate_hz

    def psd(self, signal: str, freq: np.ndarray) -> np.ndarray:
        """One-sided white-noise PSD of a channel [unit^2/Hz] at ``freq`` [Hz]: a torque meter's; 0 for the rest.

        A logged command has no noise; an encoder counter's error is not white and is simulated instead
        (:func:`noise_free`).

        Parameters
        ----------
        signal : str
            The channel.
        freq : (n,) ndarray
            [Hz]

        Returns
        -------
        (n,) ndarray
        """
        f = np.asarray(freq, dtype=float)
        if signal in ("T1", "T6"):
            m = self.sensors.torque_meter(signal)
            return np.full(f.shape, 2.0 * (m.noise_rms**2 + m.resolution**2 / 12.0) / self.daq_rate_hz)
        return np.zeros(f.shape)


def disturbance_psd(p: ProcessNoise, motor: int, speed: float, freq: np.ndarray) -> np.ndarray:
    """The one-sided PSD [(N m)^2/Hz] of one motor's unmeasured torque at the bins ``freq`` [Hz] (equally spaced).

    The broadband part's 2nd-order Butterworth shape and the load's first-order one (M2 only), each scaled to
    its rms, and each ripple order as a line of its share of the power in the bin nearest it.

    Parameters
    ----------
    p : ProcessNoise
        The levels.
    motor : {1, 6}
        M1 or M2.
    speed : float
        The motor's mean speed [rad/s].
    freq : (n,) ndarray
        Bins at a spacing df [Hz].

    Returns
    -------
    (n,) ndarray
    """
    f = np.asarray(freq, dtype=float)
    fb = p.broadband_hz
    out = p.broadband_nm**2 / (fb * (math.pi / 4.0) / math.sin(math.pi / 4.0)) / (1.0 + (f / fb) ** 4)
    if motor == 6:
        out = out + p.load_nm**2 / (p.load_hz * math.pi / 2.0) / (1.0 + (f / p.load_hz) ** 2)
    if p.ripple_nm > 0 and f.size > 1:
        df = float(f[1] - f[0])
        for order in p.ripple_orders:
            k = round(order * abs(speed) / (2.0 * math.pi) / df - f[0] / df)
            if 0 <= k < f.size:
                out[k] += p.ripple_nm**2 / len(p.ripple_orders) / df
    return out


def process_psd(params: BenchParameters, c: Candidate, p: ProcessNoise, speeds: tuple[float, float],
                freq: np.ndarray) -> np.ndarray:
    """The PSD [(rad/s)^2/Hz] the unmeasured torques of M1 and M2 leave on each output speed of a candidate.

    Open loop: through the bench's FRFs from T1 and T6.  Closed loop (the outputs are omega6): a torque on
    M1 as T1 does (G6_DR), one on M2 through G6_DR times G66/G61 of the open loop (the loop closes around
    both the same way).

    Parameters
    ----------
    params : BenchParameters
        The bench.
    c : Candidate
        The candidate test.
    p : ProcessNoise
        The levels.
    speeds : (float, float)
        The mean speeds of M1 and M2 [rad/s].
    freq : (n,) ndarray
        Bins [Hz].

    Returns
    -------
    (n_out, n) ndarray
    """
    outs = CHIRP_FRFS[c.kind].outputs
    s1, s6 = disturbance_psd(p, 1, speeds[0], freq), disturbance_psd(p, 6, speeds[1], freq)
    h1 = model_response(params, "open", "T1", outs, c.gears, None, freq)
    h6 = model_response(params, "open", "T6", outs, c.gears, None, freq)
    if c.loop == "closed":
        dr = model_response(params, "closed", "T1", outs, c.gears, c.gains, freq, c.drive)
        h1, h6 = dr, dr * h6 / h1
    return np.nan_to_num(np.abs(h1) ** 2 * s1 + np.abs(h6) ** 2 * s6)


def chirp_psd(c: Candidate, spec: TestSpec, freq: np.ndarray) -> np.ndarray:
    """The Welch PSD [unit^2/Hz] of the candidate's chirp: a(f)^2 / (2 f ln(f1/f0)) inside its band.

    Parameters
    ----------
    c : Candidate
        The candidate test.
    spec : TestSpec
        Its test.
    freq : (n,) ndarray
        [Hz]

    Returns
    -------
    (n,) ndarray
    """
    chirp = {"T6": spec.T6, "w_ref": spec.omega_ref, "T1": spec.T1}[c.input]
    assert isinstance(chirp, LogChirp)
    f = np.asarray(freq, dtype=float)
    inside = (f >= c.f0_hz) & (f <= c.f1_hz)
    a = chirp.amplitude * chirp.envelope(np.clip(f, c.f0_hz, c.f1_hz))
    with np.errstate(divide="ignore"):
        return np.where(inside, a**2 / (2.0 * np.maximum(f, 1e-12) * math.log(c.f1_hz / c.f0_hz)), 0.0)


#: The counter's error variance of a bin is its squared estimate error averaged over this relative band either way.
COUNTER_SMOOTHING = 0.1


@dataclass(frozen=True, eq=False)
class NoiseFree:
    """What the noise-free simulation of a candidate gives the prediction, on bins 1..nperseg/2.

    ``input_psd``: the Welch PSD of the chirp [unit^2/Hz]; per FRF output, ``coherence``: the coherence the
    Welch estimator itself leaves; ``counter_psd``: the PSD of the speed error [(rad/s)^2/Hz] the output's
    encoder counter adds; ``counter_log_error``: the log error ``ln(H_counted / H)`` that error leaves in the
    H1 estimate at each bin (nan outside the chirp's band); ``white_pattern``: the relative error white noise
    on the output leaves, scaled to a unit variance (its pattern along frequency: neighbouring bins of one
    Welch estimate share data).
    """

    input_psd: np.ndarray
    coherence: np.ndarray
    counter_psd: np.ndarray
    counter_log_error: np.ndarray
    white_pattern: np.ndarray
    #: the mean speeds of M1 and M2 [rad/s] (the ripple's orders follow them)
    speeds: tuple[float, float] = (0.0, 0.0)

    @property
    def counter_error(self) -> np.ndarray:
        """Half the squared log error of the counter, |ln(H_counted / H)|^2 / 2, each component's variance."""
        return 0.5 * np.abs(self.counter_log_error) ** 2


def counter_error(theta: np.ndarray, counts_per_rev: int, fs: float) -> np.ndarray:
    """The speed error [rad/s] of a counter sampled at ``fs`` [Hz] on angles ``theta`` [rad], as ingest derives it.

    The counts are the encoder's (:meth:`~pipeline.signals.sensors.Encoder.counts`: zeroed at the first
    sample), and ingest differentiates the counted angle by central differences
    (:func:`~pipeline.signals.conditioning.differentiate`), so the error is the counted angle's error
    differentiated the same way.

    Parameters
    ----------
    theta : (n,) ndarray
        [rad]
    counts_per_rev : int
        The counter's counts per revolution.
    fs : float
        [Hz]

    Returns
    -------
    (n,) ndarray
        [rad/s]
    """
    from pipeline.signals.conditioning import differentiate

    q = 2.0 * np.pi / counts_per_rev
    x = np.asarray(theta, dtype=float) - theta[0]
    return differentiate(q * np.floor(x / q + 1e-9) - x, fs)


def _band_mean(v: np.ndarray, ok: np.ndarray, rel: float) -> np.ndarray:
    """The mean of ``v`` (bins 1..n at equal spacing) where ``ok``, over bins k(1 - rel)..k(1 + rel) of each bin k."""
    k = np.arange(1, v.size + 1)
    lo = np.clip(np.floor(k * (1.0 - rel)).astype(int) - 1, 0, v.size - 1)
    hi = np.clip(np.ceil(k * (1.0 + rel)).astype(int), lo + 1, v.size)
    total = np.concatenate([[0.0], np.cumsum(np.where(ok, v, 0.0))])
    count = np.concatenate([[0], np.cumsum(ok)])
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(ok, (total[hi] - total[lo]) / (count[hi] - count[lo]), 0.0)


def noise_free(params: BenchParameters, c: Candidate, spec: TestSpec, fs: float, nperseg: int,
               noise: NoiseModel) -> NoiseFree:
    """The estimator's own coherence and the encoder counters' errors of a candidate's noise-free test.

    Even without noise a swept test's estimate is not exact: each segment cuts the response to what came
    before it (most at the low bins and the lightly damped modes), and the coherence falls short of 1 there
    (by 0.3-0.5 % at 1 Hz on the default open-loop chirp, as measured).  The test is simulated without noise
    at a rate a power of two below ``fs`` that still holds 8 times its top frequency, and estimated with
    segments of the same duration, so that its bins are the record's.

    An encoder counter's error is not white noise: on a shaft turning at a near-steady speed it is a
    function of the angle, and it leaves an FRF error up to ten times smaller at 10-80 Hz than white
    noise of its PSD would (measured on the demo's closed-loop tests).  So the simulated angles are
    interpolated (cubic) to the DAQ's rate, counted by each output's encoder, and the error's PSD and
    its H1 estimate (with segments of the same duration) give the counter's coherence and variance.

    Parameters
    ----------
    params : BenchParameters
        The bench.
    c : Candidate
        The candidate test.
    spec : TestSpec
        Its test.
    fs : float
        The record's rate [Hz].
    nperseg : int
        The Welch segment length at ``fs`` [samples].
    noise : NoiseModel
        The sensors.

    Returns
    -------
    NoiseFree
    """
    from scipy.interpolate import CubicSpline

    from pipeline.signals.spectral import WelchSettings, welch_frf

    def holds_the_drive(rate: float) -> bool:     # a sampled drive's period is a whole number of samples
        n = rate * c.drive.sample_time_s
        return not c.drive.sampled or (n >= 1 and abs(n - round(n)) < 1e-9)

    d = 1
    while fs / (2 * d) >= max(8.0 * c.f1_hz, 1000.0) and nperseg % (2 * d) == 0 and nperseg // (2 * d) >= 64 \
            and holds_the_drive(fs / (2 * d)):
        d *= 2
    rate, nper = fs / d, nperseg // d
    t = np.arange(round(c.duration_s * rate)) / rate
    sim = simulate_spec(params, spec, t, drive=c.drive)
    u = {"T6": sim.T6, "w_ref": sim.omega_ref, "T1": sim.T1}[c.input]
    assert u is not None
    dofs = [int(o[1]) - 1 for o in CHIRP_FRFS[c.kind].outputs]
    ws = WelchSettings(nperseg=nper, noverlap=round(OVERLAP * nper))
    est = welch_frf(u, [sim.omega[:, i] for i in dofs], rate, ws)
    nb = nperseg // 2
    coherence = np.ones((len(dofs), nb))
    k = min(nb, est.freq.size - 1)
    coherence[:, :k] = np.nan_to_num(est.coherence()[:, 1:k + 1], nan=0.0)
    # the counters, at the DAQ's rate
    daq = noise.daq_rate_hz
    td = np.arange(round(c.duration_s * daq)) / daq
    errors = [counter_error(CubicSpline(t, sim.theta[:, i])(td), noise.sensors.encoder(o).counts_per_rev, daq)
              for o, i in zip(CHIRP_FRFS[c.kind].outputs, dofs, strict=True)]
    nd = round(nperseg * daq / fs)
    chirp = {"T6": spec.T6, "w_ref": spec.omega_ref, "T1": spec.T1}[c.input]
    assert chirp is not None
    white = np.random.default_rng(0).standard_normal(td.size)
    q = welch_frf(chirp(td), [*errors, white], daq, WelchSettings(nperseg=nd, noverlap=round(OVERLAP * nd)))
    freq = np.arange(1, nb + 1) * fs / nperseg
    H = model_response(params, c.loop, c.input, CHIRP_FRFS[c.kind].outputs, c.gears, c.gains, freq,
                       c.drive)
    on_bins = [np.interp(freq, q.freq, e.real) + 1j * np.interp(freq, q.freq, e.imag) for e in q.Puy / q.Puu]
    puu = np.interp(freq, q.freq, q.Puu)
    _, k_eff = welch_equivalent_segments(round(c.duration_s * fs), nperseg)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        log_error = np.log1p(np.array(on_bins[:-1]) / H)
        pattern = on_bins[-1] / np.sqrt(np.interp(freq, q.freq, q.Pyy[-1]) / (puu * k_eff)) * (np.abs(H) / H)
    inside = (freq >= c.f0_hz) & (freq <= c.f1_hz)          # outside the chirp's band there is no estimate
    return NoiseFree(puu, coherence, np.array([np.interp(freq, q.freq, p) for p in q.Pyy[:-1]]),
                     np.where(inside & np.isfinite(log_error), log_error, np.nan),
                     np.where(inside, np.nan_to_num(pattern), 0.0),
                     (float(np.mean(sim.omega[:, 0])), float(np.mean(sim.omega[:, 5]))))


def welch_equivalent_segments(n: int, nperseg: int, overlap: float = OVERLAP) -> tuple[int, float]:
    """(Welch segments, their equivalent independent count) of a record of ``n`` samples, Hann window.

    Overlapping segments share noise: the variance of an averaged estimate is that of
    K / (1 + 2 sum_j (1 - j/K) rho(j)) independent ones, rho(j) the window's overlap correlation at j steps.

    Parameters
    ----------
    n : int
        Record length [samples].
    nperseg : int
        Segment length [samples].
    overlap : float
        A fraction.

    Returns
    -------
    segments : int
    equivalent : float
    """
    step = nperseg - round(overlap * nperseg)
    k = 1 + (n - nperseg) // step
    w = scipy.signal.get_window("hann", nperseg)
    e = float(w @ w)
    rho = [float(w[: nperseg - j * step] @ w[j * step:]) / e for j in range(1, min(k, -(-nperseg // step)))]
    return int(k), float(k / (1.0 + 2.0 * sum((1.0 - j / k) * r for j, r in enumerate(rho, 1))))


@dataclass(frozen=True, eq=False)
class Prediction:
    """What one candidate is predicted to give the fit.

    ``data``: its FRFs on their predicted valid bins (the model as the measurement, the predicted coherence);
    ``variance``: each bin's predicted weighted residual variance (one value per residual, as the fit orders
    them); ``A`` = J'J and ``S`` = J' diag(variance) J of the fit's weighted residuals.
    """

    candidate: Candidate
    data: list[FitData]
    variance: np.ndarray
    A: np.ndarray
    S: np.ndarray
    segments: int
    equivalent_segments: float
    preload_T1: float
    mt_swing: float
    #: G'G of the Jacobian at :func:`probe_params` (every damping positive): which coefficients act alike
    gram: np.ndarray | None = None
    #: each coefficient's tenfold change, down and up (:func:`decade_changes`): J' dr, (2, p, p), and |dr|^2, (2, p)
    decade: tuple[np.ndarray, np.ndarray] | None = None
    #: which free coefficients are zero in the parameters predicted with
    zero: np.ndarray | None = None


def probe_params(params: BenchParameters, free: tuple[str, ...]) -> BenchParameters:
    """The parameters with each zero free coefficient at the median of the positive ones.

    A coefficient at zero has no effect on the fit's log scale, yet the fit may raise it to take up another's
    change: compared at this point, two coefficients that act on the same inertia show proportional effects.

    Parameters
    ----------
    params : BenchParameters
        The bench.
    free : tuple of str
        The coefficients.

    Returns
    -------
    BenchParameters
    """
    vals = [float(getattr(params, k)) for k in free]
    pos = [v for v in vals if v > 0]
    fill = float(np.median(pos)) if pos else 1.0
    return params.with_values(**{k: (v if v > 0 else fill) for k, v in zip(free, vals, strict=True)})


def _evaluation_point(params: BenchParameters, free: tuple[str, ...]) -> np.ndarray:
    """The log parameters the Jacobian is taken at: a zero value at the fit's lower bound.

    The fit starts a zero coefficient at its floor, and where the data do not see it, it ends at the lower
    bound: there its Jacobian column is so small that the covariance leaves it out, and the interval of
    its partner on the same inertia (c6's c_GB2) is the one given that it is zero.  The plan takes the
    Jacobian there too.
    """
    return np.log([max(float(getattr(params, n)), LOWER_BOUND) for n in free])


def white_variance(g2: np.ndarray, k_eff: float) -> np.ndarray:
    """(1 - g2) / (2 g2 K_eff): the variance of each log-FRF component under white noise of coherence ``g2``.

    Parameters
    ----------
    g2 : ndarray
        Coherence.
    k_eff : float
        Equivalent independent averages.

    Returns
    -------
    ndarray
        Of the shape of ``g2``.
    """
    g = np.maximum(g2, 1e-12)
    return (1.0 - g) / (2.0 * g * k_eff)


def counter_variance(error: np.ndarray, g2: np.ndarray, k_eff: float, sel: np.ndarray) -> np.ndarray:
    """The variance the counter leaves on each bin of ``sel``: its simulated ``error`` (:class:`NoiseFree`), smoothed.

    One estimate's squared error scatters from bin to bin like the noise it is; the expected variance is
    taken as the white-noise variance of the counter's coherence ``g2`` (which follows |H| and the input
    from bin to bin) times the ratio of the simulated error to it, averaged over :data:`COUNTER_SMOOTHING`.

    Parameters
    ----------
    error : ndarray
        The counter's simulated error on the bins.
    g2 : ndarray
        Its coherence.
    k_eff : float
        Equivalent independent averages.
    sel : bool ndarray
        The bins.

    Returns
    -------
    ndarray
        On the bins of ``sel``.
    """
    base = white_variance(g2, k_eff)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = error / base
    return (base * _band_mean(ratio, sel & np.isfinite(ratio) & (base > 0), COUNTER_SMOOTHING))[sel]


def predict(params: BenchParameters, c: Candidate, noise: NoiseModel = NoiseModel(),
            free: tuple[str, ...] = DAMPING_KEYS) -> Prediction:
    """The predicted FRFs, coherence, valid bins and Fisher information of one candidate test.

    Parameters
    ----------
    params : BenchParameters
        The bench.
    c : Candidate
        The candidate test.
    noise : NoiseModel
        The sensors.
    free : tuple of str
        The coefficients.

    Returns
    -------
    Prediction
    """
    swing = mt_torque_swing(params, c)
    preload = required_preload(params, c, swing)
    if preload != c.preload_T1:
        c = replace(c, preload_T1=preload)
    spec = planned_spec(params, c)
    fs = noise.record_rate(c.kind)
    n = round(c.duration_s * fs)
    nper = default_nperseg(n, fs, c.f0_hz)
    k, k_eff = welch_equivalent_segments(n, nper)
    freq = np.fft.rfftfreq(nper, 1.0 / fs)[1:]
    inp = c.input
    nf = noise_free(params, c, spec, fs, nper, noise)
    suu, smm = nf.input_psd, noise.psd(inp, freq)
    frfs = CHIRP_FRFS[c.kind]
    H = model_response(params, c.loop, inp, frfs.outputs, c.gears, c.gains, freq, c.drive)
    proc = process_psd(params, c, noise.process, nf.speeds, freq)
    data, var, realised = [], [], []
    for i, (out, name, h) in enumerate(zip(frfs.outputs, frfs.names, H, strict=True)):
        sig = np.abs(h) ** 2 * suu
        with np.errstate(invalid="ignore", divide="ignore"):
            g2_in = np.nan_to_num(suu / (suu + smm))                                  # the input's meter
            g2_white = g2_in * np.nan_to_num(sig / (sig + noise.psd(out, freq) + proc[i]))
            g2_counter = np.nan_to_num(sig / (sig + nf.counter_psd[i]))
        g2 = nf.coherence[i] * g2_white * g2_counter
        mask, lo, hi = validity_band(freq, g2, COHERENCE_THRESHOLD, c.f0_hz, c.f1_hz)
        sel = band_bins(freq, mask, (lo, hi))
        if not sel.any():
            continue
        fd = FitData(test_id=c.id, name=name, gears=c.gears, gains=c.gains, freq=freq[sel], H=h[sel],
                     coherence=g2[sel], chain=np.ones(int(sel.sum()), complex), loop=c.loop, input=inp, output=out,
                     drive=c.drive)
        data.append(fd)
        # the fit weighs by the measured coherence (noise, counter and estimator), but its second pass corrects
        # the estimator's error: what is left to scatter is the white noise's, by the closed form, and the
        # counter's, as its simulated estimate shows it
        w, vw = _weights(g2[sel]), white_variance(g2_white[sel], k_eff)
        v = w**2 * (vw + counter_variance(nf.counter_error[i], g2_counter, k_eff, sel))
        var += [v, v]
        # one realisation of the residuals, for their correlation along frequency: the counter's own error
        # and a white noise's pattern at its closed-form variance
        r = np.nan_to_num(nf.counter_log_error[i][sel]) + nf.white_pattern[i][sel] * np.sqrt(2.0 * vw)
        realised += [w * r.real, w * r.imag]
    if not data:
        z = np.zeros((len(free), len(free)))
        return Prediction(c, [], np.zeros(0), z, z, k, k_eff, preload, swing)
    fun, theta = Objective(data, params, free), _evaluation_point(params, free)
    J = fun.jac(theta)
    probe = probe_params(params, free)
    G = Objective(data, probe, free).jac(_evaluation_point(probe, free))
    # the fit's covariance takes one residual variance and correlation per FRF and part from its residuals
    # (correlated_covariance): so does this, from the realisation
    S = correlated_meat(J, np.concatenate(realised), [v.size for v in var],
                        [d.correlated_bins for d in data for _ in range(2)])
    return Prediction(c, data, np.concatenate(var), J.T @ J, S, k, k_eff, preload, swing, G.T @ G,
                      decade_changes(fun, theta, J),
                      np.array([float(getattr(params, n)) == 0.0 for n in free]))


def decade_changes(fun: Objective, theta: np.ndarray, J: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each coefficient's tenfold change down and up: (J' dr, |dr|^2) of the residuals' exact change dr.

    dr_i = r(theta with coefficient i a decade off) - r(theta), evaluated through the model (the change of a
    lightly damped mode's peak with its damping is far from linear over a decade).  Both parts add over
    tests, so that :func:`assess` can refit the other coefficients to the change linearly, over every test.

    Parameters
    ----------
    fun : Objective
        The objective of the predicted FRFs.
    theta : (n_free,) ndarray
        Log values.
    J : (m, n_free) ndarray
        The Jacobian.

    Returns
    -------
    Jdr : (2, n_free, n_free) ndarray
        J' dr per direction (down, up) and coefficient.
    dr2 : (2, n_free) ndarray
        |dr|^2 per direction and coefficient.
    """
    r0 = fun(theta)
    eye = np.eye(theta.size)
    d = np.array([[fun(theta + s * np.log(10.0) * eye[i]) - r0 for i in range(theta.size)] for s in (-1.0, 1.0)])
    return d @ J, np.sum(d**2, axis=-1)


#: A predicted cost rise within this factor of the profile threshold is marginal (:attr:`Assessment.marginal`).
MARGIN_FACTOR = 5.0


@dataclass
class Assessment:
    """The predicted outcome of a set of tests.

    Per free parameter: the log standard deviation, the profile's (linearised) cost rise at a tenfold
    change, and the identifiable flag; ``reasons`` says why each one not identified is not.
    """

    free: tuple[str, ...]
    sigma: np.ndarray
    rise: np.ndarray
    identifiable: np.ndarray
    residuals: int
    #: each coefficient's sensitivity over the largest one's (the fit's floor is SENSITIVITY_FLOOR)
    sensitivity: np.ndarray | None = None
    reasons: dict[str, str] = field(default_factory=dict)
    #: the fit's expected cost at its optimum, half the sum of the predicted residual variances
    expected_cost: float = 0.0

    @property
    def marginal(self) -> np.ndarray:
        """Whether the predicted cost rise is within a factor :data:`MARGIN_FACTOR` of the fit's threshold.

        There the fit's verdict depends on the noise the campaign happens to have (and on how well the
        expected cost is predicted): such a coefficient may come out either way.
        """
        return (self.rise > PROFILE_THRESHOLD / MARGIN_FACTOR) & (self.rise < PROFILE_THRESHOLD * MARGIN_FACTOR)

    @property
    def factor(self) -> np.ndarray:
        """The 95 % interval's factor either way, exp(Z95 sigma)."""
        with np.errstate(over="ignore"):
            return np.exp(Z95 * self.sigma)

    @property
    def relative_width(self) -> np.ndarray:
        """The 95 % interval's width over the value, exp(Z95 sigma) - exp(-Z95 sigma)."""
        return self.factor - 1.0 / self.factor


def _covariance(A: np.ndarray, S: np.ndarray, m: int) -> np.ndarray:
    """The fit's covariance of the log parameters: m/(m - p) A^-1 S A^-1 (as :func:`correlated_covariance`)."""
    p = A.shape[0]
    inv = np.linalg.pinv(A, rcond=1e-12)
    return m / max(m - p, 1) * inv @ S @ inv


def decade_rise(preds: list[Prediction], A: np.ndarray) -> np.ndarray:
    """The profile's cost rise [cost units] with each coefficient a decade down or up, the smaller of the two.

    The change of the residuals dr is exact in the coefficient itself (:func:`decade_changes`); the others
    are refitted to it linearly: the rise is (|dr|^2 - b' A_rr^-1 b) / 2 with b = J_r' dr, the least-squares
    remainder of dr after the other coefficients' columns J_r take up what they can.

    Parameters
    ----------
    preds : list of Prediction
        The tests.
    A : (n_free, n_free) ndarray
        Their Fisher information.

    Returns
    -------
    (n_free,) ndarray
    """
    n = A.shape[0]
    parts = [p.decade for p in preds if p.decade is not None]
    if not parts:
        return np.zeros(n)
    B = np.sum([b for b, _ in parts], axis=0)
    N = np.sum([q for _, q in parts], axis=0)
    rise = np.empty((2, n))
    for i in range(n):
        rest = np.delete(np.arange(n), i)
        inv = np.linalg.pinv(A[np.ix_(rest, rest)], rcond=1e-12)
        for s in range(2):
            b = B[s, i, rest]
            rise[s, i] = 0.5 * max(N[s, i] - b @ inv @ b, 0.0)
    return rise.min(axis=0)


def assess(preds: list[Prediction], free: tuple[str, ...] = DAMPING_KEYS) -> Assessment:
    """The predicted intervals and identifiability of the tests ``preds`` together.

    The fit's rules on the prediction: the sensitivity floor, the interval factor, and the profile's cost
    rise at a tenfold change (:func:`decade_rise`) over the expected cost at the optimum; and no coefficient
    whose effect another repeats (:func:`collinear`: the fit's profile lets that one take up a decade's
    change, even from zero).

    Parameters
    ----------
    preds : list of Prediction
        The tests.
    free : tuple of str
        The coefficients.

    Returns
    -------
    Assessment
        Intervals and identifiability.
    """
    n = len(free)
    m = sum(2 * d.freq.size for p in preds for d in p.data)
    if m == 0:
        return Assessment(free, np.full(n, np.inf), np.zeros(n), np.zeros(n, bool), 0)
    A = np.sum([p.A for p in preds], axis=0)
    S = np.sum([p.S for p in preds], axis=0)
    cost0 = 0.5 * float(np.concatenate([p.variance for p in preds]).sum())
    sigma = np.sqrt(np.clip(np.diag(_covariance(A, S, m)), 0.0, None))
    sens = np.sqrt(np.diag(A) / m)
    rise = decade_rise(preds, A) / cost0
    ok = (sens > SENSITIVITY_FLOOR * sens.max()) & (Z95 * sigma < np.log(MAX_INTERVAL_FACTOR))
    ok &= ~collinear(preds) & (rise >= PROFILE_THRESHOLD)
    # the fit's intervals are those given the coefficients at zero that it does not see (fit._given_zero)
    keep = ok | ~np.any([p.zero for p in preds if p.zero is not None], axis=0)
    if not keep.all() and keep.any():
        sub = np.ix_(keep, keep)
        sigma[keep] = np.sqrt(np.clip(np.diag(_covariance(A[sub], S[sub], m)), 0.0, None))
    return Assessment(free, sigma, rise, ok, m, sens / sens.max(), expected_cost=cost0)


#: Two coefficients whose effects on the planned FRFs have a cosine above this act alike: neither is identified.
COLLINEAR_COSINE = 0.999


def cosines(preds: list[Prediction]) -> np.ndarray:
    """The cosine between each two coefficients' effects over every planned FRF (at :func:`probe_params`).

    Parameters
    ----------
    preds : list of Prediction
        The tests.

    Returns
    -------
    (n_free, n_free) ndarray
    """
    grams = [p.gram for p in preds if p.gram is not None]
    if not grams:
        return np.zeros((0, 0))
    G = np.sum(grams, axis=0)
    d = np.sqrt(np.diag(G))
    with np.errstate(invalid="ignore", divide="ignore"):
        c = np.nan_to_num(np.abs(G) / np.outer(d, d))
    np.fill_diagonal(c, 0.0)
    return c


def collinear(preds: list[Prediction]) -> np.ndarray:
    """Whether each coefficient acts like another on every planned FRF (cosine above :data:`COLLINEAR_COSINE`).

    Parameters
    ----------
    preds : list of Prediction
        The tests.

    Returns
    -------
    (n_free,) bool ndarray
    """
    c = cosines(preds)
    return c.max(axis=1) > COLLINEAR_COSINE if c.size else np.zeros(0, bool)


def explain(preds: list[Prediction], a: Assessment, params: BenchParameters) -> dict[str, str]:
    """Why each coefficient the tests do not identify is not identified.

    Its effect is compared with every other coefficient's over the planned FRFs at :func:`probe_params`: a
    cosine near 1 means the two act on the same inertia the same way and only their combination shows.

    Parameters
    ----------
    preds : list of Prediction
        The tests.
    a : Assessment
        Their assessment.
    params : BenchParameters
        The bench.

    Returns
    -------
    dict of str to str
    """
    free = a.free
    vals = [float(getattr(params, k)) for k in free]
    cos = cosines(preds)
    if not cos.size:
        cos = np.zeros((len(free), len(free)))
    out = {}
    for i, k in enumerate(free):
        if a.identifiable[i]:
            continue
        zero = " It is zero in the parameter file, and a zero damping has no effect to see." if vals[i] <= 0 else ""
        j = int(np.argmax(cos[i]))
        if not cos[i].any():
            out[k] = f"no planned FRF responds to {k} at all.{zero}"
        elif cos[i, j] > COLLINEAR_COSINE:
            out[k] = (f"{k} and {free[j]} act on the same inertia: their effects on every planned FRF are "
                      f"proportional (cosine {cos[i, j]:.5f}), so only their combination can be identified "
                      f"(tests in other gears tell them apart).{zero}")
        elif a.sensitivity is not None and a.sensitivity[i] <= SENSITIVITY_FLOOR:
            out[k] = (f"{k} barely moves any FRF in the planned bands: its effect is {a.sensitivity[i]:.2g} of the "
                      f"strongest coefficient's (the fit needs {SENSITIVITY_FLOOR:g}).{zero}")
        elif a.rise[i] < PROFILE_THRESHOLD:
            out[k] = (f"a tenfold change of {k} raises the fit's cost by {100 * a.rise[i]:.2g} % (below "
                      f"{100 * PROFILE_THRESHOLD:g} %): it barely moves any FRF in the planned bands.{zero}")
        else:
            out[k] = (f"its 95 % interval would span a factor {a.factor[i]:.3g} either way (more than "
                      f"{MAX_INTERVAL_FACTOR:g}): its effect is mostly that of {free[j]} (cosine {cos[i, j]:.3f})."
                      f"{zero}")
    return out


def _score(a: Assessment) -> tuple[int, float]:
    cap = (np.log(MAX_INTERVAL_FACTOR) / Z95) ** 2
    return int(a.identifiable.sum()), -float(np.sum(np.log(np.minimum(a.sigma**2, cap) + 1e-300)))


@dataclass
class Plan:
    """A chosen set of tests with its predicted outcome, and what no candidate could identify."""

    tests: list[Prediction]
    assessment: Assessment
    reachable: np.ndarray
    budget_s: float
    candidates: int
    noise: NoiseModel
    settings: dict[str, Any] = field(default_factory=dict)

    @property
    def duration_s(self) -> float:
        """The tests' total duration [s]."""
        return float(sum(p.candidate.duration_s for p in self.tests))


def choose(params: BenchParameters, candidates: list[Candidate], budget_s: float, *, noise: NoiseModel = NoiseModel(),
           max_pairs: int | None = None, free: tuple[str, ...] = DAMPING_KEYS, progress: Any = None) -> Plan:
    """The plan: candidates added greedily within ``budget_s`` [s] and ``max_pairs`` gear pairs.

    Each step adds the candidate that identifies the most coefficients, then (on a tie) narrows their
    intervals the most (the sum of the log variances, capped at the identifiability limit); it stops when
    no candidate that fits the budget improves either.

    Parameters
    ----------
    params : BenchParameters
        The bench.
    candidates : list of Candidate
        The tests to choose from.
    budget_s : float
        Test time [s].
    noise : NoiseModel
        The sensors.
    max_pairs : int, optional
        Gear pairs at most.
    free : tuple of str
        The coefficients.
    progress : callable, optional
        ``(item, done, total)``.

    Returns
    -------
    Plan
    """
    if not candidates:
        msg = "plan: no candidate test (give at least one gear pair and one kind)"
        raise ParameterError(msg)
    if not budget_s > 0:
        msg = f"--budget: expected a time budget > 0 s, got {budget_s:g}"
        raise ParameterError(msg)
    from pipeline.parallel import fork_results

    preds: list[Prediction] = fork_results(
        lambda i: predict(params, candidates[i], noise, free), len(candidates),
        done=(lambda i, count: progress(f"predicted {candidates[i].id}", count, len(candidates))) if progress else None)
    reachable = assess(preds, free).identifiable
    chosen: list[Prediction] = []
    current = assess([], free)
    while True:
        used = sum(p.candidate.duration_s for p in chosen)
        pairs = {p.candidate.gears for p in chosen}
        best, best_score = None, _score(current)
        for p in preds:
            c = p.candidate
            if p in chosen or used + c.duration_s > budget_s + 1e-9:
                continue
            if max_pairs is not None and c.gears not in pairs and len(pairs) >= max_pairs:
                continue
            s = _score(assess([*chosen, p], free))
            if s[0] > best_score[0] or (s[0] == best_score[0] and s[1] > best_score[1] + 1e-3):
                best, best_score = p, s
        if best is None:
            break
        chosen.append(best)
        current = assess(chosen, free)
    final = assess(chosen, free)
    final.reasons = explain(chosen, final, params)
    # what some set of candidates identifies: all of them together, or the plan (more tests can widen the
    # fit's intervals, so the plan may see a coefficient that every candidate together does not)
    return Plan(chosen, final, reachable | final.identifiable, budget_s, len(candidates), noise)


def _test_entry(params: BenchParameters, p: Prediction) -> dict[str, Any]:
    """A planned test as a manifest ``[[tests]]`` entry (``docs/raw-format.md``), with what the plan expects of it."""
    from pipeline.synth import spec_entry

    c = p.candidate
    entry = spec_entry(planned_spec(params, c)) | {"file": f"{c.id}.mcap"}
    entry["expected"] = {"preload_T1_Nm": p.preload_T1, "mt_torque_swing_Nm": round(p.mt_swing, 3),
                         "frfs": {d.name: {"valid_from_hz": round(float(d.freq[0]), 4),
                                           "valid_to_hz": round(float(d.freq[-1]), 4), "bins": int(d.freq.size)}
                                  for d in p.data}}
    return entry


def plan_document(params: BenchParameters, plan: Plan, settings: dict[str, Any]) -> dict[str, Any]:
    """The plan as a document.

    ``[plan]`` (settings, totals), ``[noise]``, ``[[tests]]`` (manifest entries a campaign.toml takes as
    they are) and ``[[predicted]]`` (per coefficient: identifiable, interval, reason).

    Parameters
    ----------
    params : BenchParameters
        The bench.
    plan : Plan
        The plan.
    settings : dict
        What it was made with.

    Returns
    -------
    dict
    """
    from pipeline import __version__

    a = plan.assessment
    predicted = []
    for i, k in enumerate(a.free):
        row: dict[str, Any] = {"parameter": k, "value": float(getattr(params, k)),
                               "identifiable": bool(a.identifiable[i]), "marginal": bool(a.marginal[i]),
                               "reachable": bool(plan.reachable[i]),
                               "cost_rise_tenfold_pct": round(100.0 * float(min(a.rise[i], 1e9)), 4)}
        if a.identifiable[i]:
            row.update(sigma_log=float(a.sigma[i]), ci95_factor=float(a.factor[i]),
                       ci95_relative_width=float(a.relative_width[i]))
        else:
            row["reason"] = a.reasons.get(k, "")
        predicted.append(row)
    s = plan.noise.sensors
    return {
        "plan": {"generator": f"benchcal {__version__} plan", **settings, "budget_s": plan.budget_s,
                 "duration_s": plan.duration_s, "candidates": plan.candidates, "tests": len(plan.tests),
                 "identifiable": int(a.identifiable.sum()), "reachable": int(plan.reachable.sum()),
                 "expected_fit_cost": round(a.expected_cost, 4), "residuals": a.residuals},
        "noise": {"T1": s.t1.noise_rms, "T6": s.t6.noise_rms, "w1": s.em1.ppr, "w3": s.ed.ppr, "w6": s.em2.ppr,
                  "daq_rate_hz": plan.noise.daq_rate_hz, "drive_rate_hz": plan.noise.drive_rate_hz},
        "process": plan.noise.process.to_mapping(),
        "tests": [_test_entry(params, p) for p in plan.tests],
        "predicted": predicted,
    }


def noise_from_document(doc: dict[str, Any], where: str) -> NoiseModel:
    """The noise model of a plan document's ``[noise]`` table (the bench's sensors for a key not given).

    Parameters
    ----------
    doc : dict
        The plan document.
    where : str
        The file, for the error messages.

    Returns
    -------
    NoiseModel
    """
    n = doc.get("noise", {})
    if not isinstance(n, dict):
        msg = f"{where}: [noise] must be a table"
        raise ParameterError(msg)
    values = {k: n[k] for k in ("T1", "T6", "w1", "w3", "w6") if k in n}
    scales = {k: n[f"{k}_full_scale_nm"] for k in ("T1", "T6") if f"{k}_full_scale_nm" in n}
    for k, v in (values | {f"{k}_full_scale_nm": v for k, v in scales.items()}).items():
        if not isinstance(v, int | float) or isinstance(v, bool):
            msg = f"{where}: noise {k!r} must be a number, got {v!r}"
            raise ParameterError(msg)
    try:
        sensors = BENCH_SENSORS.with_noise(**values).with_full_scale(**scales)
    except ParameterError as e:
        msg = f"{where}: {e}"
        raise ParameterError(msg) from None
    return NoiseModel(sensors, float(n.get("daq_rate_hz", 10_000.0)), float(n.get("drive_rate_hz", 1_000.0)),
                      ProcessNoise.from_mapping(doc.get("process", {}), where))
