"""FRFs of one ingested chirp test: the estimate, its validity band, the model beside it, and the estimator's bias.

Pure: a :class:`~pipeline.records.TestRecord` and settings in, an :class:`FrfResult` out.  The FRFs a test
defines come from :data:`pipeline.model.responses.CHIRP_FRFS` (plus the entry's ``frf_pairs``); the model
FRF beside each estimate is seen through the same :class:`~pipeline.signals.chain.MeasurementChain`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from pipeline.errors import ConfigError, FormatError
from pipeline.model.bench import Bench
from pipeline.model.benchfrf import bench_response
from pipeline.model.drive import IDEAL, Drive
from pipeline.model.frf import zoh_factor
from pipeline.model.params import BenchParameters, Gains, GearPair, entry_gains
from pipeline.model.responses import CHIRP_FRFS, model_response
from pipeline.records import TestRecord
from pipeline.signals.benchchirp import chirp_input, kind_channels
from pipeline.signals.benchtest import TestSimulation, simulate_record
from pipeline.signals.chain import MeasurementChain
from pipeline.signals.excitation import find_excitation
from pipeline.signals.spectral import (
    ESTIMATORS,
    WelchSettings,
    band_reasons,
    default_nperseg,
    lpm_dof,
    lpm_frf,
    validity_band,
    welch_frf,
)

#: Estimators of :class:`FrfSettings`: the Welch ones and the local polynomial method.
FRF_ESTIMATORS = (*ESTIMATORS, "lpm")


@dataclass(frozen=True)
class FrfSettings:
    """Settings of the FRF estimate.

    Attributes
    ----------
    estimator : str
        ``H1``, ``H2`` or ``Hv`` (Welch), or ``lpm`` (local polynomial method on the full record).
    coherence_threshold : float
        Coherence a valid Welch bin reaches, in (0, 1).
    welch : WelchSettings
        Segment length, overlap, window, detrend and averaging of the Welch estimate.
    lpm_half_width, lpm_order : int
        The local polynomial method's half width n [bins] and polynomial order.
    max_rel_error : float
        The largest relative standard error of a valid LPM bin (its equivalent coherence threshold
        1/(1 + 2 max_rel_error^2) replaces ``coherence_threshold``).
    overlap : float
        Segment overlap (fraction) when ``welch.noverlap`` is not given.  75 %: the squared Hann window
        then adds up to a constant, so every instant of a chirp weighs the same in Puu and Puy, and the
        ringing of a lightly damped mode is not weighted differently from the excitation that caused it
        (at 50 % the estimate of the synthetic chirp is 16 % off at the 58 Hz mode without any noise, at
        75 % 8 %).
    """

    estimator: str = "H1"
    coherence_threshold: float = 0.9
    welch: WelchSettings = field(default_factory=WelchSettings)
    lpm_half_width: int = 24
    lpm_order: int = 2
    max_rel_error: float = 0.02
    overlap: float = 0.75

    def __post_init__(self) -> None:
        """Check every setting's range."""
        if not 0.0 <= self.overlap < 1.0:
            msg = f"overlap: expected 0 <= overlap < 1, got {self.overlap}"
            raise ConfigError(msg)
        if self.estimator not in FRF_ESTIMATORS:
            msg = f"estimator: expected one of {', '.join(FRF_ESTIMATORS)}, got {self.estimator!r}"
            raise ConfigError(msg)
        if self.lpm_order < 0 or self.lpm_half_width < 1 or lpm_dof(self.lpm_half_width, self.lpm_order) < 1:
            msg = (f"lpm: half width {self.lpm_half_width} and order {self.lpm_order}: expected order >= 0 and "
                   f"2n+1 > 2(order+1) bins, so that the noise keeps a degree of freedom")
            raise ConfigError(msg)
        if not 0.0 < self.max_rel_error < 1.0:
            msg = f"max relative error: expected 0 < value < 1, got {self.max_rel_error}"
            raise ConfigError(msg)
        if not 0.0 < self.coherence_threshold < 1.0:
            msg = f"coherence threshold: expected 0 < threshold < 1, got {self.coherence_threshold}"
            raise ConfigError(msg)


@dataclass(frozen=True, eq=False)
class FrfResult:
    """The FRFs of one test, all on one frequency grid.

    Attributes
    ----------
    freq : (n_f,) ndarray
        Frequencies [Hz].
    H, coherence, valid, model : (n_out, n_f) ndarray
        Estimate, (equivalent) coherence, validity mask, and the model FRF seen through the chain.
    band : (n_out, 2) ndarray
        Validity band [Hz] of each FRF.
    Puu : (n_f,) ndarray and Pyy : (n_out, n_f) ndarray
        Auto-spectra of the input and the outputs.
    sigma : (n_out, n_f) ndarray or None
        Standard error of H (LPM only).
    """

    test_id: str
    kind: str
    input: str
    names: tuple[str, ...]
    outputs: tuple[str, ...]
    freq: np.ndarray
    H: np.ndarray
    coherence: np.ndarray
    valid: np.ndarray
    band: np.ndarray
    model: np.ndarray
    Puu: np.ndarray
    Pyy: np.ndarray
    nperseg: int
    n_segments: int
    settings: dict[str, Any]
    sigma: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class _Estimate:
    freq: np.ndarray
    H: np.ndarray
    coherence: np.ndarray
    Puu: np.ndarray
    Pyy: np.ndarray
    sigma: np.ndarray | None
    threshold: float
    nperseg: int
    n_segments: int
    method: dict[str, Any]
    valid_lo: float | None
    valid_hi: float | None


def excitation_band(entry: dict[str, Any], signal: str) -> tuple[float | None, float | None]:
    """The band [Hz] of the entry's log chirp on ``signal`` (low, high), or (None, None) without one.

    Parameters
    ----------
    entry : dict
        A test's manifest entry.
    signal : str
        The excited signal (``T1``, ``T6``, ``w_ref``).

    Returns
    -------
    (float or None, float or None)
        [Hz]
    """
    ex = find_excitation(entry, signal, "log_chirp")
    if ex is None:
        return None, None
    lo, hi = sorted((float(ex["f0_hz"]), float(ex["f1_hz"])))
    return lo, hi


def estimate_band(entry: dict[str, Any], inp: str, settings: dict[str, Any], freq: np.ndarray
                  ) -> tuple[float | None, float | None]:
    """The band [Hz] an FRF file's bins were held to: the chirp's, less the LPM window's reach at each end.

    Parameters
    ----------
    entry : dict
        The test's manifest entry.
    inp : str
        The FRF's input signal.
    settings : dict
        The FRF file's settings (``lpm.half_width`` for the LPM).
    freq : (n,) ndarray
        Its bin frequencies [Hz].

    Returns
    -------
    (float or None, float or None)
    """
    f_lo, f_hi = excitation_band(entry, inp) if entry else (None, None)
    if "lpm" in settings and freq.size > 1:          # the LPM's window may not reach past the excitation
        reach = settings["lpm"]["half_width"] * float(freq[1] - freq[0])
        f_lo = f_lo + reach if f_lo is not None else None
        f_hi = f_hi - reach if f_hi is not None else None
    return f_lo, f_hi


def band_edge_reasons(entry: dict[str, Any], x: Mapping[str, Any], settings: Mapping[str, Any]) -> tuple[str, str]:
    """What sets each edge of a stored FRF's validity band (:func:`pipeline.signals.spectral.band_reasons`).

    Parameters
    ----------
    entry : dict
        The test's manifest entry (its excitation).
    x : mapping
        The FRF as its file holds it: ``freq``, ``coherence``, ``band``, ``input``.
    settings : mapping
        The FRF file's settings (its ``coherence_threshold``; ``lpm`` for the LPM).

    Returns
    -------
    low, high : str
    """
    freq = np.asarray(x["freq"])
    f_lo, f_hi = estimate_band(entry, str(x["input"]), dict(settings), freq)
    return band_reasons(freq, np.asarray(x["coherence"]), float(settings.get("coherence_threshold", 0.9)),
                        (float(x["band"][0]), float(x["band"][1])), f_lo, f_hi)


def test_gains(entry: dict[str, Any], loop: str) -> Gains | None:
    """The gains of a test entry; required (a clear error) for a closed-loop test.

    Parameters
    ----------
    entry : dict
        A test's manifest entry.
    loop : {"open", "closed"}
        The test's loop.

    Returns
    -------
    Gains or None
        None for an open-loop test.
    """
    gains = entry_gains(entry)
    if gains is None and loop == "closed":
        msg = f"test {entry['id']!r}: a closed-loop test needs its [tests.gains] (kp, ki, kd, tf)"
        raise ConfigError(msg)
    return gains


def record_model(params: BenchParameters, rec: TestRecord, inp: str, outputs: tuple[str, ...],
                 freq: np.ndarray, drive: Drive = IDEAL) -> np.ndarray:
    """The model FRF (n_out, n_f) of a chirp record's ``outputs`` to ``inp``, for its gears and gains.

    Parameters
    ----------
    params : BenchParameters
        The bench.
    rec : TestRecord
        The chirp test.
    inp : str
        Its input signal.
    outputs : tuple of str
        Output signals.
    freq : (n_f,) ndarray
        Frequencies [Hz] > 0.
    drive : Drive
        The drive a closed-loop test ran through.

    Returns
    -------
    (n_out, n_f) complex ndarray
    """
    loop = CHIRP_FRFS[rec.kind].loop
    gears = GearPair(rec.entry["g1"], rec.entry["g2"])
    return model_response(params, loop, inp, outputs, gears, test_gains(rec.entry, loop), freq, drive)


def frf_outputs(rec: TestRecord) -> tuple[str, list[tuple[str, str]]]:
    """The input of a chirp test's FRFs and its (output, FRF name) pairs.

    The input of a chirp test's FRFs and its (output, FRF name) pairs: the kind's, then the entry's ``frf_pairs``
    (named ``<out>_<in>``).

    Parameters
    ----------
    rec : TestRecord
        A chirp test.

    Returns
    -------
    inp : str
        The input signal.
    pairs : list of (str, str)
        (output signal, FRF name).

    Raises
    ------
    ConfigError
        A ``frf_pairs`` entry that is not ``[input, output]`` with the kind's input.
    """
    spec = CHIRP_FRFS[rec.kind]
    inp = spec.input
    pairs = list(zip(spec.outputs, spec.names, strict=True))
    for p in rec.entry.get("frf_pairs", []):
        if not (isinstance(p, list) and len(p) == 2 and p[0] == inp):
            msg = f"test {rec.test_id!r}: frf_pairs entries must be [input, output] with input {inp!r}, got {p!r}"
            raise ConfigError(msg)
        pairs.append((p[1], f"{p[1]}_{p[0]}"))
    return inp, pairs


def _lpm(rec: TestRecord, u: np.ndarray, ys: list[np.ndarray], settings: FrfSettings,
         f_lo: float | None, f_hi: float | None) -> _Estimate:
    lp = lpm_frf(u, ys, rec.fs, f_lo or 0.0, f_hi or rec.fs / 2, half_width=settings.lpm_half_width,
                 order=settings.lpm_order)
    method = {"lpm": {"half_width": lp.half_width, "order": lp.order, "dof": lp.dof,
                      "max_rel_error": settings.max_rel_error}}
    # a bin whose 2n+1 window reaches past the chirp's band fits a polynomial to bins without
    # excitation: 20 standard errors off at the synthetic chirp's start, so it is not valid
    reach = lp.half_width * rec.fs / rec.n
    return _Estimate(lp.freq, lp.H, lp.equivalent_coherence(), lp.Puu, lp.Pyy, lp.sigma,
                     1.0 / (1.0 + 2.0 * settings.max_rel_error**2), rec.n, 1, method,
                     f_lo + reach if f_lo is not None else None, f_hi - reach if f_hi is not None else None)


def _welch(rec: TestRecord, u: np.ndarray, ys: list[np.ndarray], settings: FrfSettings,
           f_lo: float | None, f_hi: float | None) -> _Estimate:
    nper = settings.welch.nperseg or default_nperseg(rec.n, rec.fs, f_lo)
    noverlap = settings.welch.noverlap if settings.welch.noverlap is not None else round(settings.overlap * nper)
    ws = replace(settings.welch, nperseg=nper, noverlap=noverlap)
    est = welch_frf(u, ys, rec.fs, ws)
    return _Estimate(est.freq, est.frf(settings.estimator), est.coherence(), est.Puu, est.Pyy, None,
                     settings.coherence_threshold, nper, est.n_segments, {"welch": asdict(ws)}, f_lo, f_hi)


def _estimate(rec: TestRecord, inp: str, outs: tuple[str, ...], settings: FrfSettings
              ) -> tuple[_Estimate, list[tuple[np.ndarray, float, float]]]:
    """The estimate of ``outs`` over ``inp`` inside the chirp's band, and each FRF's validity (mask, low, high).

    Raises
    ------
    FormatError
        A signal is not in the record.
    """
    for name in (inp, *outs):
        if name not in rec.signals:
            msg = f"test {rec.test_id!r}: signal {name!r} is not in the ingested record"
            raise FormatError(msg)
    f_lo, f_hi = excitation_band(rec.entry, inp)
    u, ys = rec.signals[inp].values, [rec.signals[o].values for o in outs]
    est = (_lpm if settings.estimator == "lpm" else _welch)(rec, u, ys, settings, f_lo, f_hi)
    masks = [validity_band(est.freq, est.coherence[i], est.threshold, est.valid_lo, est.valid_hi)
             for i in range(len(outs))]
    return est, masks


def estimate_record(rec: TestRecord, params: BenchParameters, settings: FrfSettings,
                    chain: MeasurementChain | None = None, drive: Drive = IDEAL) -> FrfResult:
    """FRFs of one ingested chirp test (Welch, or the local polynomial method).

    Parameters
    ----------
    rec : TestRecord
        An ingested chirp test (``ol_chirp``, ``rst_chirp`` or ``dr_chirp``).
    params : BenchParameters
        The bench whose model FRF is stored beside each estimate.
    settings : FrfSettings
        The estimator and its settings.
    chain : MeasurementChain, optional
        The holds and sensors the model is seen through (none by default).
    drive : Drive
        The drive a closed-loop test ran through (the model's loop closes through it).

    Returns
    -------
    FrfResult
        The FRFs by name (frequencies [Hz], H, coherence, validity band, model), and the settings used.

    Raises
    ------
    ConfigError
        A kind that defines no FRF, a bad ``frf_pairs`` entry, a closed-loop test without gains.
    FormatError
        A signal the FRFs need is not in the record.
    """
    chain = chain or MeasurementChain()
    if rec.kind not in CHIRP_FRFS:
        msg = f"test {rec.test_id!r}: kind {rec.kind!r} defines no FRF (chirp kinds: {', '.join(CHIRP_FRFS)})"
        raise ConfigError(msg)
    inp, pairs = frf_outputs(rec)
    outs = tuple(o for o, _ in pairs)
    est, masks = _estimate(rec, inp, outs, settings)
    model = record_model(params, rec, inp, outs, est.freq, drive)
    model = model * np.array([chain.through(drive).response(est.freq, inp, o) for o in outs])
    bw = chain.bandwidths
    s = {"estimator": settings.estimator, "coherence_threshold": est.threshold, **est.method,
         "input_hold_hz": chain.input_hold_hz(inp),
         "sensor_bandwidths_hz": {k: bw[k] for k in (inp, *outs) if k in bw}}
    return FrfResult(test_id=rec.test_id, kind=rec.kind, input=inp, names=tuple(n for _, n in pairs),
                     outputs=outs, freq=est.freq, H=est.H, coherence=est.coherence,
                     valid=np.array([m for m, _, _ in masks]), band=np.array([(lo, hi) for _, lo, hi in masks],
                                                                            dtype=float),
                     model=model, Puu=est.Puu, Pyy=est.Pyy, nperseg=est.nperseg, n_segments=est.n_segments,
                     settings=s, sigma=est.sigma)


def logged_factor(chain: MeasurementChain, rec: TestRecord, inp: str, out: str, freq_hz: np.ndarray) -> np.ndarray:
    """What the logging does to a described bench's model FRF ``out``/``inp``: a command's hold, the differences.

    The chain's hold of a logged command (:meth:`~pipeline.signals.chain.MeasurementChain.response`) and,
    where ingest took the output's speed from an encoder's counts (:func:`differenced`), the central
    differences' sin(w T)/(w T), T the record's sample interval.

    Parameters
    ----------
    chain : MeasurementChain
        The campaign's.
    rec : TestRecord
        The test (its rate and how each speed was derived).
    inp, out : str
        The FRF's input and output signals.
    freq_hz : (k,) ndarray
        [Hz]

    Returns
    -------
    (k,) complex ndarray
    """
    seen = chain.response(freq_hz, inp, out)
    return seen * np.sinc(2.0 * freq_hz / rec.fs) if differenced(rec, out) else seen


def differenced(rec: TestRecord, name: str) -> bool:
    """Whether ingest derived the record's signal ``name`` from an angle by central differences.

    A speed from an encoder's counts is seen through the differences' sin(w T)/(w T) (T the record's sample
    interval); a speed the logger wrote as a speed is not.

    Parameters
    ----------
    rec : TestRecord
        The ingested test.
    name : str
        One of its signals.

    Returns
    -------
    bool
    """
    return "angle differentiated by central differences" in rec.signals[name].method


def estimate_bench_record(rec: TestRecord, bench: Bench, settings: FrfSettings,
                          chain: MeasurementChain | None = None) -> FrfResult:
    """FRFs of one ingested chirp test of a described bench: every encoder body's speed over the swept input.

    The estimate is :func:`estimate_record`'s (Welch or LPM, the validity band from the coherence inside the
    chirp's band); the model beside it is the description's (:func:`~pipeline.model.benchfrf.bench_response`,
    the entry's ``gears`` table and gains), seen through the chain's hold of a logged command and, for a
    speed ingest differenced from counts, the differences' sin(w T)/(w T).

    Parameters
    ----------
    rec : TestRecord
        An ingested ``ol_chirp``, ``rst_chirp`` or ``dr_chirp`` of a campaign on ``bench``.
    bench : Bench
        The described bench.
    settings : FrfSettings
        The estimator and its settings.
    chain : MeasurementChain, optional
        The holds the model is seen through (none by default).

    Returns
    -------
    FrfResult
        FRFs named ``<output>_<input>`` (``w_IM_T_drive``).

    Raises
    ------
    ConfigError
        A kind that is not a chirp of the bench, a closed-loop test without gains, a gear the bench lacks.
    FormatError
        A signal the FRFs need is not in the record.
    """
    chain = chain or MeasurementChain()
    loop, inp = chirp_input(bench, rec.kind)
    outs = kind_channels(bench, rec.kind)[1:]
    est, masks = _estimate(rec, inp, outs, settings)
    gears = {str(k): str(v) for k, v in rec.entry.get("gears", {}).items()}
    pos = est.freq > 0                                 # the model at 0 Hz is not defined; its bin is never valid
    model = np.full((len(outs), est.freq.size), np.nan, complex)
    model[:, pos] = bench_response(bench, loop, inp, outs, gears, test_gains(rec.entry, loop), est.freq[pos])
    model = model * np.array([logged_factor(chain, rec, inp, o, est.freq) for o in outs])
    s = {"estimator": settings.estimator, "coherence_threshold": est.threshold, **est.method,
         "input_hold_hz": chain.input_hold_hz(inp), "bench": bench.name}
    return FrfResult(test_id=rec.test_id, kind=rec.kind, input=inp, names=tuple(f"{o}_{inp}" for o in outs),
                     outputs=outs, freq=est.freq, H=est.H, coherence=est.coherence,
                     valid=np.array([m for m, _, _ in masks]),
                     band=np.array([(lo, hi) for _, lo, hi in masks], dtype=float), model=model, Puu=est.Puu,
                     Pyy=est.Pyy, nperseg=est.nperseg, n_segments=est.n_segments, settings=s, sigma=est.sigma)


#: Degree of freedom (0-based) of each speed signal a simulation gives.
_SPEED_DOF = {f"w{i}": i - 1 for i in range(1, 7)}


def estimator_bias(rec: TestRecord, params: BenchParameters, settings: dict[str, Any],
                   input_hold_hz: float | None, simulated: tuple[TestSimulation, int] | None = None,
                   drive: Drive = IDEAL) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """What the FRF estimator itself does to the model, by FRF name, as ``(freq, factor)`` on the estimate's bins.

    The test is simulated with ``params`` (same inputs, gears and gains) and estimated with the same
    settings and estimator as the measurement (``settings``, the FRF file's settings); the factor is that
    estimate over the model FRF seen through the input hold.  For a lightly damped mode swept by a chirp
    the Welch estimate is biased even without noise (the windows cut the ringing that outlasts the
    excitation): multiplying the model by the factor compares like with like.  ``simulated`` is the
    test's :func:`~pipeline.signals.benchtest.simulate_record` when already at hand.

    Parameters
    ----------
    rec : TestRecord
        A chirp test.
    params : BenchParameters
        The model to simulate.
    settings : dict
        The FRF file's settings.
    input_hold_hz : float or None
        The rate the input is held at [Hz].
    simulated : (TestSimulation, int), optional
        The simulation, with its decimation, when already at hand.
    drive : Drive
        The drive a closed-loop test is simulated through.

    Returns
    -------
    dict of str to (ndarray, complex ndarray)
        FRF name -> (frequencies [Hz], factor).
    """
    inp, outputs = frf_outputs(rec)
    pairs = [(o, n) for o, n in outputs if o in _SPEED_DOF]
    sim, m = simulated or simulate_record(rec, params, input_hold_hz, drive)
    u_full = {"T1": sim.T1, "T6": sim.T6, "w_ref": sim.omega_ref}[inp]
    if u_full is None:
        msg = f"test {rec.test_id!r}: the simulation has no input {inp!r} (an open-loop test has no speed reference)"
        raise ConfigError(msg)
    u = u_full[::m]
    ys = [sim.omega[::m, _SPEED_DOF[o]] for o, _ in pairs]
    if settings.get("estimator") == "lpm":
        lo, hi = excitation_band(rec.entry, inp)
        lp = settings["lpm"]
        est = lpm_frf(u, ys, rec.fs, lo or 0.0, hi or rec.fs / 2, half_width=lp["half_width"], order=lp["order"])
        freq, Hs = est.freq, est.H
    else:
        w = settings.get("welch", {})
        ws = WelchSettings(nperseg=w.get("nperseg"), noverlap=w.get("noverlap"), window=w.get("window", "hann"),
                           detrend=w.get("detrend", "constant"), average=w.get("average", "mean"))
        welch = welch_frf(u, ys, rec.fs, ws)
        freq, Hs = welch.freq, welch.frf(settings.get("estimator", "H1"))
    model = record_model(params, rec, inp, tuple(o for o, _ in pairs), freq, drive)
    if not (drive.sampled and inp == "w_ref"):     # a sampled drive reads its reference at its own instants
        model = model * zoh_factor(freq, rec.fs * m)
    with np.errstate(divide="ignore", invalid="ignore"):
        return {n: (freq, Hs[i] / model[i]) for i, (_, n) in enumerate(pairs)}
