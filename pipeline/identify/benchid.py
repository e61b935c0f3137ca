"""Damping identification on a described bench (``docs/bench-format.md``): a synthetic campaign and its fit.

What the paper's Sect. 3 does for Eq. 1, for any bench: chirp tests simulated on the bench
(:mod:`pipeline.signals.benchchirp`), their Welch FRFs, and the fit of the bench's damping coefficients
(:attr:`~pipeline.model.bench.Bench.damping_names`) to them by :func:`pipeline.identify.fit.fit_damping`
through :class:`~pipeline.model.benchfrf.BenchModel`.  Before a lab builds a test programme for its bench,
this says which of its damping coefficients the programme's FRFs identify, and how well, against a truth
it chooses.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pipeline.errors import ConfigError
from pipeline.identify.campaign import WELCH_CORRELATED_BINS, with_estimator_bias
from pipeline.identify.fit import FitData, FitResult, fit_damping
from pipeline.model.bench import Bench
from pipeline.model.benchfrf import (
    BenchModel,
    Selection,
    bench_response,
    controlled_motor,
    disturbance_motor,
    rigid_inertia,
    rigid_speeds,
)
from pipeline.model.params import TABLE3, Gains
from pipeline.signals.benchchirp import CHIRP_LOOPS, BenchChirp, BenchNoise, ChirpEstimate, estimate_chirp
from pipeline.signals.excitation import LogChirp
from pipeline.signals.sensors import Encoder
from pipeline.signals.spectral import WelchSettings


@dataclass(frozen=True)
class BenchProgramme:
    """A synthetic campaign on a described bench: which chirps, how long, at what rate and level.

    Attributes
    ----------
    kinds : tuple of str
        The chirp kinds, each run once per selection of gears (:data:`~pipeline.signals.benchchirp.CHIRP_LOOPS`).
    selections : tuple of Selection
        The gears each kind runs in (``((),)``: every stage's default).
    gains : Gains
        The PID of the closed-loop tests.
    f_min_hz, f_max_hz : float
        The sweep's band [Hz].
    sweep_s : float
        The sweep's duration [s] (the record is a second longer: it starts at rest).
    fs : float
        Sample rate [Hz], also the inputs' hold.
    swing_rad_s : float
        The speed swing [rad/s] the torque chirps give the bench's rigid motion at ``f_min_hz``, and the
        speed reference chirp's amplitude.
    noise : BenchNoise
        The unmeasured torques and the steady speed.
    """

    kinds: tuple[str, ...] = tuple(CHIRP_LOOPS)
    selections: tuple[Selection, ...] = ((),)
    gains: Gains = field(default=TABLE3)
    f_min_hz: float = 1.0
    f_max_hz: float = 400.0
    sweep_s: float = 60.0
    fs: float = 5000.0
    swing_rad_s: float = 5.0
    noise: BenchNoise = field(default_factory=BenchNoise)


@dataclass(frozen=True, eq=False)
class BenchIdentification:
    """A described bench's synthetic campaign and the fit of its damping.

    Attributes
    ----------
    bench : Bench
        The bench.
    truth : dict of str to float
        The damping coefficients the campaign was simulated with [N m s/rad].
    estimates : list of ChirpEstimate
        The tests' FRFs.
    result : FitResult
        The fit (``params`` a :class:`~pipeline.model.benchfrf.BenchModel`).
    """

    bench: Bench
    truth: dict[str, float]
    estimates: list[ChirpEstimate]
    result: FitResult[BenchModel]
    #: the FRFs as the last fit saw them (their chains through the estimator's bias)
    data: list[FitData] = field(default_factory=list)
    #: what the campaign could not do well (an encoder that counts too slowly), one line each
    notes: list[str] = field(default_factory=list)

    def rows(self) -> list[dict[str, Any]]:
        """One row per damping coefficient: truth, fitted value, 95 % interval, identifiable, covered, error."""
        r = self.result
        out = []
        for i, name in enumerate(r.free):
            true = self.truth[name]
            ok = bool(r.identifiable[i])
            out.append({"parameter": name, "truth": true, "fitted": float(r.values[i]),
                        "ci_low": float(r.ci_low[i]), "ci_high": float(r.ci_high[i]), "identifiable": ok,
                        "covered": bool(r.ci_low[i] <= true <= r.ci_high[i]) if ok else None,
                        "error_pct": 100.0 * (float(r.values[i]) / true - 1.0) if ok and true > 0 else None})
        return out


def chirp_tests(bench: Bench, programme: BenchProgramme, values: Mapping[str, Any] | None = None
                ) -> list[BenchChirp]:
    """The programme's tests, their amplitudes from the bench's rigid inertia (:class:`BenchProgramme`).

    Parameters
    ----------
    bench : Bench
        The bench.
    programme : BenchProgramme
        The campaign.
    values : mapping, optional
        Parameter values that replace the description's.

    Returns
    -------
    list of BenchChirp
    """
    tests = []
    w0 = 2.0 * np.pi * programme.f_min_hz
    for sel in programme.selections:
        a = bench.mck(dict(sel), values)
        speeds = rigid_speeds(bench, dict(sel), values)
        inertia = rigid_inertia(bench, dict(sel), values)     # the rigid motion's, at the controlled body
        for kind in programme.kinds:
            if kind == "rst_chirp":
                amplitude = programme.swing_rad_s
            else:
                motor = controlled_motor(bench) if kind == "ol_chirp" else disturbance_motor(bench)
                ratio = 1.0 if motor is None else float(speeds[a.bodies.index(motor.body)])
                amplitude = inertia * w0 * programme.swing_rad_s / ratio
            label = "-".join(f"{s}{g}" for s, g in sel) or "default"
            tests.append(BenchChirp(f"{kind}_{label}", kind, sel,
                                    LogChirp(programme.f_min_hz, programme.f_max_hz, programme.sweep_s,
                                             amplitude=amplitude, t_start=1.0),
                                    None if CHIRP_LOOPS[kind] == "open" else programme.gains))
    return tests


#: The lowest bin a fit takes, in bins: below it the Hann window's main lobe reaches 0 Hz, where the record's
#: mean and drift leak in (without noise, the thruster's open-loop FRF was 1.5 % high at 1-3 Hz, within
#: 0.05 % above 10 Hz).
LOWEST_BIN = 3


def fit_data_of(est: ChirpEstimate) -> list[FitData]:
    """One chirp test's FRFs as fit data, each on its valid bins from the :data:`LOWEST_BIN`-th up.

    Parameters
    ----------
    est : ChirpEstimate
        The test's estimates.

    Returns
    -------
    list of FitData
        Named ``OUTPUT/INPUT`` (``w_J22/T_drive``); the ones with no valid bin left out.
    """
    out = []
    lowest = LOWEST_BIN * est.freq[1]                 # the Hann window's main lobe around 0 Hz
    for i, o in enumerate(est.outputs):
        v = est.valid[i] & (est.freq >= lowest)
        if v.any():
            out.append(FitData(test_id=est.test.test_id, name=f"{o}/{est.input}", gears=est.test.gears,
                               gains=est.test.gains, freq=est.freq[v], H=est.H[i, v], coherence=est.coherence[i, v],
                               chain=est.chain[v], correlated_bins=WELCH_CORRELATED_BINS, loop=est.loop,
                               input=est.input, output=o))
    return out


def identify_bench(bench: Bench, programme: BenchProgramme = BenchProgramme(), *,
                   truth: Mapping[str, float] | None = None, free: tuple[str, ...] | None = None, seed: int = 0,
                   n_starts: int = 12, bias_passes: int = 1,
                   progress: Callable[[str, int, int], None] | None = None) -> BenchIdentification:
    """Simulate the programme on the bench at ``truth``, estimate its FRFs and fit every damping coefficient.

    Parameters
    ----------
    bench : Bench
        The bench: one speed-controlled motor, at least one encoder.
    programme : BenchProgramme
        The tests.
    truth : mapping, optional
        Values of the bench's damping coefficients that replace the description's in the simulation (the
        fit starts from the description's).
    free : tuple of str, optional
        The coefficients to fit (default every one, :attr:`~pipeline.model.bench.Bench.damping_names`); the
        others are held at the truth.
    seed : int
        The process noise's and the encoders' draws.
    n_starts : int
        The fit's random starts.
    bias_passes : int
        Fits with the model seen through the estimator (:func:`estimator_biases`): the first at the
        description's damping, each further one at the last fit's; 0 fits without.
    progress : callable, optional
        Called with (what, done, total).

    Returns
    -------
    BenchIdentification

    Raises
    ------
    ConfigError
        No encoder, no damping to identify, a negative damping or none at all in the truth.
    """
    damping = bench.damping_names
    if not any(s.kind == "encoder" for s in bench.sensors):
        msg = f"bench {bench.name!r}: no encoder to measure an FRF with (sensors kind = \"encoder\")"
        raise ConfigError(msg)
    free = damping if free is None else tuple(free)
    unknown = [n for n in (*free, *(truth or {})) if n not in damping]
    if unknown or not free:
        msg = (f"bench {bench.name!r}: {unknown[0]!r} is not one of its damping coefficients "
               f"({', '.join(damping) or 'none'})" if unknown else f"bench {bench.name!r}: no damping to identify")
        raise ConfigError(msg)
    values = {**{n: float(bench.parameters[n]) for n in damping}, **{k: float(v) for k, v in (truth or {}).items()}}
    negative = [n for n in damping if not values[n] >= 0]
    if negative or not any(values[n] > 0 for n in damping):
        msg = (f"bench {bench.name!r}: damping {negative[0]!r} is {values[negative[0]]:g} in the truth; expected >= 0"
               if negative else f"bench {bench.name!r}: every damping is 0 in the truth; the simulated bench would "
               f"ring for ever (--set {damping[0]}=VALUE)")
        raise ConfigError(msg)
    tests = chirp_tests(bench, programme, values)
    rng = np.random.default_rng(seed)
    estimates = []
    for k, test in enumerate(tests):
        if progress:
            progress(f"chirps: {test.test_id}", k, len(tests))
        estimates.append(estimate_chirp(bench, test, programme.fs, rng, values, programme.noise))
    if progress:
        progress("chirps", len(tests), len(tests))
    data = [d for e in estimates for d in fit_data_of(e)]
    if not data:
        msg = f"bench {bench.name!r}: no FRF has a valid bin (coherence below 0.9 everywhere)"
        raise ConfigError(msg)
    report = None if progress is None else (lambda i, n: progress(f"fit: local fit {i + 1}", i, n))
    held = {n: values[n] for n in damping if n not in free}       # the coefficients not fitted: at the truth
    prior = BenchModel(bench, held)
    at = {n: prior.value(n) for n in damping}                     # the description's, where not held
    result: FitResult[BenchModel] | None = None
    seen = data
    for k in range(max(bias_passes, 1)):  # each pass sees the model through the estimator at the last values
        if bias_passes and progress:
            progress("estimator bias", k, bias_passes)
        seen = with_estimator_bias(data, estimator_biases(bench, tests, programme, at))[0] if bias_passes else data
        if bias_passes and progress:
            progress("estimator bias", k + 1, bias_passes)
        start = None if result is None else dict(zip(result.free, result.values, strict=True))
        result = fit_damping(seen, prior, free, start=start, n_starts=n_starts if result is None else 1, seed=seed,
                             progress=report)
        if progress:
            progress("fit", len(result.starts), len(result.starts))
        at = dict(result.params.values)
    assert result is not None
    return BenchIdentification(bench, {n: values[n] for n in free}, estimates, result, seen,
                               slow_encoders(bench, programme, values))


#: The fewest counts per sample at which an encoder's quantization behaves as noise in the fit.  Below it the
#: error follows the motion: on the thruster at 50 rad/s J22's encoder advances 1.1 counts per sample, and
#: J12's and J22's damping to ground came out +13 % and -12 % outside their intervals, in three seeds of
#: three (with exact speeds, or at 200 rad/s, 4.4 counts, within their intervals).
MIN_COUNTS_PER_SAMPLE = 4.0


def slow_encoders(bench: Bench, programme: BenchProgramme, values: Mapping[str, float] | None = None) -> list[str]:
    """A line for each encoder that advances fewer than :data:`MIN_COUNTS_PER_SAMPLE` counts per sample.

    Parameters
    ----------
    bench : Bench
        The bench.
    programme : BenchProgramme
        Its steady speed and log rate.
    values : mapping, optional
        Parameter values that replace the description's.

    Returns
    -------
    list of str
    """
    out = []
    for sel in programme.selections:
        speeds = rigid_speeds(bench, dict(sel), values) * programme.noise.speed_rad_s
        index = {b.name: i for i, b in enumerate(bench.bodies)}
        for s in (x for x in bench.sensors if x.kind == "encoder"):
            cpr = Encoder(s.name, s.ppr, s.quadrature, s.interpolation or None).counts_per_rev
            per_sample = abs(speeds[index[s.on]]) * cpr / (2.0 * np.pi * programme.fs)
            if per_sample < MIN_COUNTS_PER_SAMPLE:
                out.append(f"encoder {s.name} on {s.on} advances {per_sample:.2g} counts per sample at "
                           f"{programme.noise.speed_rad_s:g} rad/s: its quantization follows the motion, and "
                           f"the dampings it sees may be biased beyond their intervals (run faster: --speed)")
    return out


def estimator_biases(bench: Bench, tests: list[BenchChirp], programme: BenchProgramme, values: Mapping[str, float],
                     welch: Mapping[str, tuple[WelchSettings, str]] | None = None,
                     ) -> dict[str, dict[str, tuple[np.ndarray, np.ndarray]]]:
    """What the FRF estimator does to each test's FRFs at ``values``: a noise-free record's estimate over the model.

    The chirp's start from rest, the sweep's passage through a Welch segment and the window's leakage make
    the estimate differ from the FRF even without noise (the thruster's open loop: +1.5 % at 1-3 Hz); the
    same test simulated without process noise and with exact speeds, estimated the same way, measures it.

    Parameters
    ----------
    bench : Bench
        The bench.
    tests : list of BenchChirp
        The tests.
    programme : BenchProgramme
        Their sample rate and steady speed.
    values : mapping
        The damping (and any other values) to simulate at.
    welch : mapping, optional
        Test id -> the Welch settings and estimator its FRFs were estimated with (a logged campaign's FRF
        files'); default :func:`~pipeline.signals.benchchirp.estimate_chirp`'s.

    Returns
    -------
    dict
        Test id -> FRF name -> (frequencies [Hz], factor), as
        :func:`~pipeline.identify.campaign.with_estimator_bias` takes them.
    """
    out: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]] = {}
    quiet = BenchNoise(torque_nm=0.0, speed_rad_s=programme.noise.speed_rad_s)
    for test in tests:
        ws, estimator = (welch or {}).get(test.test_id, (None, "H1"))
        e = estimate_chirp(bench, test, programme.fs, np.random.default_rng(0), dict(values), quiet, counted=False,
                           welch=ws, estimator=estimator)
        f = e.freq[1:]
        model = bench_response(bench, e.loop, e.input, e.outputs, dict(test.gears), test.gains, f, values)
        with np.errstate(invalid="ignore", divide="ignore"):
            factor = e.H[:, 1:] / (model * e.chain[1:])
        out[test.test_id] = {f"{o}/{e.input}": (f, factor[i]) for i, o in enumerate(e.outputs)}
    return out
