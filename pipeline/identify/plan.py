"""Test design: which chirp tests identify which damping coefficients, and how well, before the bench is booked.

For a candidate test (a chirp kind on a gear pair, with its band, amplitude, duration and preload) the
plan predicts what the FRF stage will estimate and the fit will do with it:

- the input's auto-spectrum from the chirp's law (a log sweep of amplitude a(f) spends T/(f ln(f1/f0))
  seconds per hertz, so its Welch PSD is a(f)^2 / (2 f ln(f1/f0))), and the output's, |H|^2 times it;
- each channel's noise spectrum from the sensor models: a torque meter's white noise and resolution,
  2 (sigma^2 + r^2/12) / fs; an encoder speed's quantisation, differentiated, (2 pi f)^2 2 (q^2/12) / fs
  with q = 2 pi / counts per revolution;
- the coherence gamma^2 = Suu/(Suu + Smm) x |H|^2 Suu / (|H|^2 Suu + Snn), its valid bins by the FRF
  stage's own rule (:func:`~pipeline.signals.spectral.validity_band`);
- the variance of each bin's log-FRF error, (1 - gamma^2) / (gamma^2 K_eff), with K_eff the Welch
  segments' equivalent independent count under the window's overlap;
- the Fisher information of the fit's weighted residuals over those bins, J'J with J the fit's own
  Jacobian (:class:`~pipeline.identify.fit.Objective`), and the fit's covariance of the log parameters
  with the residual variance it will see;
- identifiability by the fit's own rules (sensitivity, interval factor, and the profile's cost rise at a
  tenfold change, linearised), and no coefficient whose effect another repeats on every planned FRF.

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
    FLOOR,
    MAX_INTERVAL_FACTOR,
    PROFILE_THRESHOLD,
    SENSITIVITY_FLOOR,
    Z95,
    FitData,
    Objective,
    _weights,
)
from pipeline.model.params import DAMPING_KEYS, TABLE3, BenchParameters, Gains, GearPair
from pipeline.model.responses import CHIRP_FRFS, model_response, mt_torque_response, mt_torque_row
from pipeline.model.statespace import closed_loop
from pipeline.signals.benchtest import steady_state
from pipeline.signals.excitation import LogChirp
from pipeline.signals.sensors import BENCH_SENSORS, Sensors
from pipeline.signals.spectral import default_nperseg, validity_band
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
    """The largest MT torque amplitude [N m] of the chirp over its band (the FRF's peak within +-10 %)."""
    fine = np.geomspace(c.f0_hz / 1.1, c.f1_hz * 1.1, 2000)
    return float(c.amplitude * np.max(np.abs(mt_torque_response(params, c.loop, c.input, c.gears, c.gains, fine))))


def mt_torque_mean(params: BenchParameters, c: Candidate, preload_T1: float) -> float:
    """The MT stage's mean torque [N m] at M2 speed ``c.omega6`` with M1's ``preload_T1`` (closed loop)."""
    if c.gains is None:
        msg = f"test {c.id}: a closed-loop test needs gains"
        raise ParameterError(msg)
    sys = closed_loop(params, c.gears, c.gains)
    x0, _ = steady_state(sys.A, sys.B, np.array([preload_T1, 0.0, c.omega6, 0.0]), np.array([0.0, c.omega6, 0, 0]))
    return float(mt_torque_row(params, c.gears, sys.A.shape[0]) @ x0)


def required_preload(params: BenchParameters, c: Candidate, swing: float) -> float:
    """M1's preload [N m] that keeps the MT torque one-signed with :data:`MT_MARGIN` (at least ``c.preload_T1``).

    The open-loop torque chirp keeps it by its amplitude profile instead (:func:`pipeline.synth.shaped_profile`).
    A closed-loop chirp's MT torque swings by ``swing`` (:func:`mt_torque_swing`); its mean is affine in the
    preload.
    """
    if c.loop == "open":
        return c.preload_T1
    m0, m1 = mt_torque_mean(params, c, 0.0), mt_torque_mean(params, c, 1.0)
    slope = m1 - m0
    need = (swing / MT_MARGIN * np.sign(slope) - m0) / slope if slope else math.inf
    return float(max(c.preload_T1, math.ceil(need)))


def planned_spec(params: BenchParameters, c: Candidate) -> TestSpec:
    """The test of a candidate as the synthetic campaign runs it (:func:`pipeline.synth.chirp_test`)."""
    return chirp_test(params, c.id, c.kind, c.gears, c.duration_s, f0=c.f0_hz, f1=c.f1_hz, amplitude=c.amplitude,
                      omega6=c.omega6, preload_T1=c.preload_T1, gains=c.gains or TABLE3,
                      notes=f"planned {c.kind} on {c.gears.g1}:{c.gears.g2}")


@dataclass(frozen=True)
class NoiseModel:
    """The sensors and the logger's rates that set each channel's noise spectrum."""

    sensors: Sensors = BENCH_SENSORS
    daq_rate_hz: float = 10_000.0
    drive_rate_hz: float = 1_000.0

    def record_rate(self, kind: str) -> float:
        """The record's rate [Hz]: the lowest of its channels' (a speed reference logged by the drive)."""
        return self.drive_rate_hz if kind == "rst_chirp" else self.daq_rate_hz

    def psd(self, signal: str, freq: np.ndarray) -> np.ndarray:
        """One-sided noise PSD of a channel [unit^2/Hz] at ``freq`` [Hz] (0 for a logged command)."""
        f = np.asarray(freq, dtype=float)
        if signal in ("T1", "T6"):
            m = self.sensors.torque_meter(signal)
            return np.full(f.shape, 2.0 * (m.noise_rms**2 + m.resolution**2 / 12.0) / self.daq_rate_hz)
        if signal in ("w1", "w3", "w6"):
            q = 2.0 * np.pi / self.sensors.encoder(signal).counts_per_rev
            return (2.0 * np.pi * f) ** 2 * 2.0 * (q**2 / 12.0) / self.daq_rate_hz
        return np.zeros(f.shape)


def chirp_psd(c: Candidate, spec: TestSpec, freq: np.ndarray) -> np.ndarray:
    """The Welch PSD [unit^2/Hz] of the candidate's chirp: a(f)^2 / (2 f ln(f1/f0)) inside its band."""
    chirp = {"T6": spec.T6, "w_ref": spec.omega_ref, "T1": spec.T1}[c.input]
    assert isinstance(chirp, LogChirp)
    f = np.asarray(freq, dtype=float)
    inside = (f >= c.f0_hz) & (f <= c.f1_hz)
    a = chirp.amplitude * chirp.envelope(np.clip(f, c.f0_hz, c.f1_hz))
    with np.errstate(divide="ignore"):
        return np.where(inside, a**2 / (2.0 * np.maximum(f, 1e-12) * math.log(c.f1_hz / c.f0_hz)), 0.0)


def estimator_coherence(params: BenchParameters, c: Candidate, spec: TestSpec, fs: float, nperseg: int
                        ) -> np.ndarray:
    """The coherence the Welch estimator itself leaves on the noise-free test, (n_out, nperseg/2) from the first bin.

    Even without noise a swept test's estimate is not exact: each segment cuts the response to what came
    before it (most at the low bins and the lightly damped modes), and the coherence falls short of 1 there
    (by 0.3-0.5 % at 1 Hz on the default open-loop chirp, as measured).  The test is simulated without noise
    at a rate a power of two below ``fs`` that still holds 8 times its top frequency, and estimated with
    segments of the same duration, so that its bins are the record's.
    """
    from pipeline.signals.spectral import WelchSettings, welch_frf

    d = 1
    while fs / (2 * d) >= max(8.0 * c.f1_hz, 1000.0) and nperseg % (2 * d) == 0 and nperseg // (2 * d) >= 64:
        d *= 2
    rate, nper = fs / d, nperseg // d
    sim = simulate_spec(params, spec, np.arange(round(c.duration_s * rate)) / rate)
    u = {"T6": sim.T6, "w_ref": sim.omega_ref, "T1": sim.T1}[c.input]
    assert u is not None
    ys = [sim.omega[:, int(o[1]) - 1] for o in CHIRP_FRFS[c.kind].outputs]
    est = welch_frf(u, ys, rate, WelchSettings(nperseg=nper, noverlap=round(OVERLAP * nper)))
    out = np.ones((len(ys), nperseg // 2))
    k = min(nperseg // 2, est.freq.size - 1)
    out[:, :k] = np.nan_to_num(est.coherence()[:, 1:k + 1], nan=0.0)
    return out


def welch_equivalent_segments(n: int, nperseg: int, overlap: float = OVERLAP) -> tuple[int, float]:
    """(Welch segments, their equivalent independent count) of a record of ``n`` samples, Hann window.

    Overlapping segments share noise: the variance of an averaged estimate is that of
    K / (1 + 2 sum_j (1 - j/K) rho(j)) independent ones, rho(j) the window's overlap correlation at j steps.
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


def probe_params(params: BenchParameters, free: tuple[str, ...]) -> BenchParameters:
    """The parameters with each zero free coefficient at the median of the positive ones.

    A coefficient at zero has no effect on the fit's log scale, yet the fit may raise it to take up another's
    change: compared at this point, two coefficients that act on the same inertia show proportional effects.
    """
    vals = [float(getattr(params, k)) for k in free]
    pos = [v for v in vals if v > 0]
    fill = float(np.median(pos)) if pos else 1.0
    return params.with_values(**{k: (v if v > 0 else fill) for k, v in zip(free, vals, strict=True)})


def _evaluation_point(params: BenchParameters, free: tuple[str, ...]) -> np.ndarray:
    """The log parameters the Jacobian is taken at (a zero value at the fit's start floor)."""
    return np.log([max(float(getattr(params, n)), FLOOR) for n in free])


def predict(params: BenchParameters, c: Candidate, noise: NoiseModel = NoiseModel(),
            free: tuple[str, ...] = DAMPING_KEYS) -> Prediction:
    """The predicted FRFs, coherence, valid bins and Fisher information of one candidate test."""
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
    suu = chirp_psd(c, spec, freq)
    smm = noise.psd(inp, freq)
    frfs = CHIRP_FRFS[c.kind]
    H = model_response(params, c.loop, inp, frfs.outputs, c.gears, c.gains, freq)
    g2_est = estimator_coherence(params, c, spec, fs, nper)
    data, var = [], []
    for out, name, h, ge in zip(frfs.outputs, frfs.names, H, g2_est, strict=True):
        sig = np.abs(h) ** 2 * suu
        with np.errstate(invalid="ignore", divide="ignore"):
            g2_noise = np.nan_to_num(suu / (suu + smm) * sig / (sig + noise.psd(out, freq)))
        g2 = ge * g2_noise
        mask, lo, hi = validity_band(freq, g2, COHERENCE_THRESHOLD, c.f0_hz, c.f1_hz)
        sel = mask & (freq >= lo) & (freq <= hi)
        if not sel.any():
            continue
        fd = FitData(test_id=c.id, name=name, gears=c.gears, gains=c.gains, freq=freq[sel], H=h[sel],
                     coherence=g2[sel], chain=np.ones(int(sel.sum()), complex), loop=c.loop, input=inp, output=out)
        data.append(fd)
        # the fit weighs by the measured coherence (noise and estimator both), but its second pass corrects
        # the estimator's error: what is left to scatter is the noise's
        gn = np.maximum(g2_noise[sel], 1e-12)
        v = _weights(g2[sel]) ** 2 * (1.0 - gn) / (2.0 * gn * k_eff)
        var += [v, v]
    if not data:
        z = np.zeros((len(free), len(free)))
        return Prediction(c, [], np.zeros(0), z, z, k, k_eff, preload, swing)
    J = Objective(data, params, free).jac(_evaluation_point(params, free))
    probe = probe_params(params, free)
    G = Objective(data, probe, free).jac(_evaluation_point(probe, free))
    # the fit's covariance takes one residual variance per FRF and part (correlated_covariance): so does this
    variance = np.concatenate([np.full(v.size, v.mean()) for v in var])
    return Prediction(c, data, np.concatenate(var), J.T @ J, J.T @ (variance[:, None] * J), k, k_eff, preload,
                      swing, G.T @ G)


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


def assess(preds: list[Prediction], free: tuple[str, ...] = DAMPING_KEYS) -> Assessment:
    """The predicted intervals and identifiability of the tests ``preds`` together.

    The fit's rules on the prediction: the sensitivity floor, the interval factor, and the profile's cost
    rise at a tenfold change, linearised: 0.9^2 / (2 [A^-1]_ii) over the expected cost at the optimum;
    and no coefficient whose effect another repeats (:func:`collinear`: the fit's profile lets that one
    take up a decade's change, even from zero).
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
    # a decade down takes 90 % of the coefficient away: linearised in the coefficient itself (not its log,
    # which would extrapolate the effect to ln 10 and overstate it), the refitted cost rises by
    # 0.9^2 / (2 [A^-1]_ii); a decade up rises more, so the smaller is this
    with np.errstate(divide="ignore"):
        rise = 0.5 * 0.9**2 / np.diag(np.linalg.pinv(A, rcond=1e-12)) / cost0
    ok = (sens > SENSITIVITY_FLOOR * sens.max()) & (Z95 * sigma < np.log(MAX_INTERVAL_FACTOR))
    ok &= ~collinear(preds)
    return Assessment(free, sigma, rise, ok & (rise >= PROFILE_THRESHOLD), m, sens / sens.max())


#: Two coefficients whose effects on the planned FRFs have a cosine above this act alike: neither is identified.
COLLINEAR_COSINE = 0.999


def cosines(preds: list[Prediction]) -> np.ndarray:
    """The cosine between each two coefficients' effects over every planned FRF (at :func:`probe_params`)."""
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
    """Whether each coefficient acts like another on every planned FRF (cosine above :data:`COLLINEAR_COSINE`)."""
    c = cosines(preds)
    return c.max(axis=1) > COLLINEAR_COSINE if c.size else np.zeros(0, bool)


def explain(preds: list[Prediction], a: Assessment, params: BenchParameters) -> dict[str, str]:
    """Why each coefficient the tests do not identify is not identified.

    Its effect is compared with every other coefficient's over the planned FRFs at :func:`probe_params`: a
    cosine near 1 means the two act on the same inertia the same way and only their combination shows.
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
    """
    if not candidates:
        msg = "plan: no candidate test (give at least one gear pair and one kind)"
        raise ParameterError(msg)
    if not budget_s > 0:
        msg = f"--budget: expected a time budget > 0 s, got {budget_s:g}"
        raise ParameterError(msg)
    preds = []
    for i, c in enumerate(candidates):
        if progress:
            progress(f"predicting {c.id}", i, len(candidates))
        preds.append(predict(params, c, noise, free))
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
                 "identifiable": int(a.identifiable.sum()), "reachable": int(plan.reachable.sum())},
        "noise": {"T1": s.t1.noise_rms, "T6": s.t6.noise_rms, "w1": s.em1.ppr, "w3": s.ed.ppr, "w6": s.em2.ppr,
                  "daq_rate_hz": plan.noise.daq_rate_hz, "drive_rate_hz": plan.noise.drive_rate_hz},
        "tests": [_test_entry(params, p) for p in plan.tests],
        "predicted": predicted,
    }


def noise_from_document(doc: dict[str, Any], where: str) -> NoiseModel:
    """The noise model of a plan document's ``[noise]`` table (the bench's sensors for a key not given)."""
    n = doc.get("noise", {})
    if not isinstance(n, dict):
        msg = f"{where}: [noise] must be a table"
        raise ParameterError(msg)
    values = {k: n[k] for k in ("T1", "T6", "w1", "w3", "w6") if k in n}
    for k, v in values.items():
        if not isinstance(v, int | float) or isinstance(v, bool):
            msg = f"{where}: noise {k!r} must be a number, got {v!r}"
            raise ParameterError(msg)
    return NoiseModel(BENCH_SENSORS.with_noise(**values), float(n.get("daq_rate_hz", 10_000.0)),
                      float(n.get("drive_rate_hz", 1_000.0)))
