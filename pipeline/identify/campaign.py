"""The damping fit of a whole campaign: measured FRFs to fit data, and the two-pass fit of the paper.

Pass one fits the model (seen through the measurement chain) to every measured FRF.  Pass two simulates
every chirp test at that optimum, estimates its FRFs the way the measured ones were
(:func:`~pipeline.signals.frfest.estimator_bias`), and refits from the optimum with each model seen
through the estimator as well: simulated against measured FRFs, as the paper fits them.  This removes the
Welch estimator's bias at lightly damped modes.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from typing import Any, Protocol

import numpy as np

from pipeline.errors import ConfigError
from pipeline.identify.fit import (
    DRIVE_TIME_CONSTANTS,
    LOWER_BOUND,
    FitData,
    FitResult,
    bootstrap,
    campaign_drive,
    fit_damping,
    model_of,
    start_value,
)
from pipeline.model.drive import IDEAL, Drive
from pipeline.model.params import DAMPING_KEYS, BenchParameters, GearPair, entry_gains
from pipeline.model.responses import CHIRP_FRFS
from pipeline.records import TestRecord
from pipeline.signals.chain import MeasurementChain
from pipeline.signals.frfest import estimator_bias
from pipeline.signals.spectral import band_bins

#: Bins along frequency that share data with each Welch bin (a Hann window's reach).
WELCH_CORRELATED_BINS = 10
#: The estimator's bias depends on the parameters it is simulated at: the bias-corrected fit is repeated
#: with the bias at its own result until no identifiable coefficient moves by more than BIAS_TOLERANCE of
#: its own standard deviation (in ln p), at most BIAS_PASSES times.  One pass left c3, c5 and c_SA1 up to
#: 20 % off on short records, with intervals of a few per cent.
BIAS_PASSES = 6
BIAS_TOLERANCE = 0.25


@dataclass(frozen=True, eq=False)
class CampaignFit:
    """The campaign's fit: the result, the data it was fitted to, and the estimator's bias factors.

    Attributes
    ----------
    result : FitResult
        The final fit (the second pass with ``correct_estimator``).
    data : list of FitData
        The fitted FRFs (their chain times the estimator's bias in the second pass).
    factors : list of ndarray
        The estimator's bias on each FRF's bins (empty without ``correct_estimator``).
    bootstrap : (n_bootstrap, n_free) ndarray or None
        Refitted values over FRF resamples.
    correct_estimator : bool
        Whether the second pass ran.
    """

    result: FitResult
    data: list[FitData]
    factors: list[np.ndarray]
    bootstrap: np.ndarray | None
    correct_estimator: bool

    def bootstrap_interval(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The bootstrap's 2.5 and 97.5 percentiles per free parameter, or None without resamples.

        Returns
        -------
        (ndarray, ndarray) or None
            The low and high ends (n_free,), in the parameters' SI units.
        """
        if self.bootstrap is None:
            return None
        lo, hi = np.percentile(self.bootstrap, [2.5, 97.5], axis=0)
        return lo, hi


def fit_data(test_id: str, entry: dict[str, Any], frfs: Mapping[str, Mapping[str, Any]], settings: dict[str, Any],
             chain: MeasurementChain, drive: Drive = IDEAL) -> list[FitData]:
    """The FRFs of one chirp test as fit data, each restricted to its valid bins inside its band.

    ``frfs`` are the test's FRFs by name (``freq``, ``H``, ``coherence``, ``valid``, ``band``, ``input``,
    ``output``), ``settings`` the estimator's (its ``estimator`` and, for the LPM, ``lpm.half_width``).

    Parameters
    ----------
    test_id : str
        The test.
    entry : dict
        Its manifest entry (gears, gains).
    frfs : mapping
        Its FRFs by name.
    settings : dict
        The estimator's settings.
    chain : MeasurementChain
        The holds and sensors the model is seen through.
    drive : Drive
        The drive the closed-loop tests ran through (the campaign's ``bench.toml`` ``[drive]``).

    Returns
    -------
    list of FitData
        One per FRF with a valid bin: frequencies [Hz], measured H, weights, model chain.
    """
    gains = entry_gains(entry)
    kind = entry.get("kind")
    if kind not in CHIRP_FRFS:
        msg = f"test {test_id!r}: kind {kind!r} defines no FRF to fit"
        raise ConfigError(msg)
    reach = (2 * int(settings["lpm"]["half_width"]) + 1 if settings.get("estimator") == "lpm"
             else WELCH_CORRELATED_BINS)
    out = []
    for name, x in frfs.items():
        sel = band_bins(x["freq"], x["valid"], x["band"])
        fr = x["freq"][sel]
        out.append(FitData(test_id=test_id, name=name, gears=GearPair(entry["g1"], entry["g2"]), gains=gains,
                           freq=fr, H=x["H"][sel], coherence=x["coherence"][sel],
                           chain=chain.through(drive).response(fr, x["input"], x["output"]), correlated_bins=reach,
                           loop=CHIRP_FRFS[kind].loop, input=str(x["input"]), output=str(x["output"]),
                           drive=drive))
    return out


def with_estimator_bias(data: list[FitData], biases: Mapping[str, Mapping[str, tuple[np.ndarray, np.ndarray]]]
                        ) -> tuple[list[FitData], list[np.ndarray]]:
    """The fit data with each model seen through the FRF estimator too.

    The fit data with each model seen through the FRF estimator too: every chain times the bias
    (``biases[test_id][name]``, as ``(freq, factor)``) on its bins.

    Parameters
    ----------
    data : list of FitData
        The fit data.
    biases : mapping
        Test id -> FRF name -> (frequencies [Hz], factor).

    Returns
    -------
    data : list of FitData
        With the bias in each chain.
    factors : list of complex ndarray
        The bias on each FitData's bins.
    """
    out, factors = [], []
    for d in data:
        freq, b = biases[d.test_id][d.name]
        k = np.clip(np.searchsorted(freq, d.freq), 0, freq.size - 1)
        if not np.allclose(freq[k], d.freq, rtol=1e-12, atol=0.0):
            msg = f"test {d.test_id!r}: the FRF's bins are not those of its settings (rerun 'benchcal frf')"
            raise ConfigError(msg)
        factors.append(b[k])
        out.append(replace(d, chain=d.chain * b[k]))
    return out, factors


def campaign_biases(params: BenchParameters, records: Mapping[str, TestRecord],
                    frf_settings: Mapping[str, dict[str, Any]], hold_hz: float | None, drive: Drive = IDEAL
                    ) -> dict[str, dict[str, tuple[np.ndarray, np.ndarray]]]:
    """The estimator's bias of every chirp test at ``params`` (:func:`~pipeline.signals.frfest.estimator_bias`).

    Each test is simulated and estimated in a worker of its own (:func:`~pipeline.parallel.fork_map`).

    Parameters
    ----------
    params : BenchParameters
        The model simulated.
    records : mapping
        Test id -> the chirp test's record.
    frf_settings : mapping
        Test id -> its FRF settings.
    hold_hz : float or None
        The input hold's rate [Hz].
    drive : Drive
        The drive the closed-loop tests are simulated through.

    Returns
    -------
    dict
        Test id -> FRF name -> (frequencies [Hz], factor).
    """
    from pipeline.parallel import fork_results

    ids = list(records)
    biases = fork_results(lambda i: estimator_bias(records[ids[i]], params, frf_settings[ids[i]], hold_hz,
                                                   drive=drive), len(ids))
    return dict(zip(ids, biases, strict=True))


def _restart(res: FitResult, base: BenchParameters, drive: Drive) -> dict[str, float]:
    """The next pass's start: ``res``'s values, but the prior's for any pinned at the lower bound.

    A coefficient pinned at the bound is often a neighbour's damping taken over by another coefficient (c3,
    c_SA1 and c_SA2 act on neighbouring inertias); starting it again from the prior lets the fit leave that
    valley when the data allow.
    """
    out = {}
    for n, v in zip(res.free, res.values, strict=True):
        out[n] = start_value(n, base, drive) if v <= LOWER_BOUND * (1 + 1e-3) else float(v)
    return out


def fit_campaign(data: list[FitData], base: BenchParameters, *, free: tuple[str, ...] = DAMPING_KEYS,
                 records: Mapping[str, TestRecord] | None = None,
                 frf_settings: Mapping[str, dict[str, Any]] | None = None, hold_hz: float | None = None,
                 n_starts: int = 12, seed: int = 0, n_bootstrap: int = 0,
                 progress: Callable[[str, int, int], None] | None = None) -> CampaignFit:
    """Fit a campaign's FRFs; with ``records`` (the chirp tests) and their ``frf_settings``, in two passes.

    Parameters
    ----------
    data : list of FitData
        Every measured FRF on its valid bins (:func:`fit_data`).
    base : BenchParameters
        The parameters the fit starts from and keeps for the parameters not freed.
    free : tuple of str
        The Table 1 parameters to fit (default the damping set).
    records, frf_settings : mapping of test id, optional
        The chirp tests and their estimator settings; given, the second pass corrects the estimator's bias.
    hold_hz : float, optional
        The input hold rate of the simulation [Hz].
    n_starts, seed : int
        Random starts of the global stage and their seed.
    n_bootstrap : int
        Bootstrap resamples over the FRFs (0: none).
    progress : callable, optional
        ``(step, done, total)``: the global stage's starts, then each estimator-bias pass.

    Returns
    -------
    CampaignFit
        The fit (values, 95 % intervals, identifiability, per-FRF residuals), the bias factors and the
        bootstrap's values.
    """
    correct = records is not None
    starts_done = (lambda k, n: progress("random starts of the global fit", k, n)) if progress else None
    res = fit_damping(data, base, free, n_starts=n_starts, seed=seed, profile=not correct, progress=starts_done)
    factors: list[np.ndarray] = []
    if records is not None:
        raw, evaluations, starts = data, res.n_evaluations, list(res.starts)
        for i in range(BIAS_PASSES):
            if progress:
                progress("estimator-bias passes (simulated tests)", i, BIAS_PASSES)
            # the tests simulated through the drive as fitted so far (the campaign's, when no key of it is free)
            biases = campaign_biases(res.params, records, frf_settings or {}, hold_hz, res.drive)
            data, factors = with_estimator_bias(raw, biases)
            new = fit_damping(data, base, free, start=_restart(res, base, campaign_drive(raw)), n_starts=1, seed=seed,
                              profile=False)
            evaluations += new.n_evaluations
            starts += new.starts
            with np.errstate(divide="ignore", invalid="ignore"):     # unidentifiable: sigma 0 or inf
                moved = (np.abs(np.log(new.values / res.values)) / new.log_sigma)[new.identifiable]
            res = new
            if not moved.size or moved.max() < BIAS_TOLERANCE:
                break
        # the result's intervals, flags and profile, on the data seen through the estimator at the result
        if progress:
            progress("intervals and profile", 0, 1)
        res = fit_damping(data, base, free, start=dict(zip(res.free, map(float, res.values), strict=True)),
                          n_starts=1, seed=seed)
        res = replace(res, n_evaluations=res.n_evaluations + evaluations, starts=starts + res.starts)
    boot = bootstrap(data, res, n_bootstrap, seed=seed) if n_bootstrap else None
    return CampaignFit(res, data, factors, boot, correct)


def kept_priors(fitted: BenchParameters, prior: BenchParameters, free: tuple[str, ...], identifiable: np.ndarray,
                values: np.ndarray) -> tuple[BenchParameters, dict[str, str]]:
    """The parameters every later stage uses: the fitted ones, but the prior for each one not identified.

    Parameters
    ----------
    fitted, prior : BenchParameters
        The fit's parameters and those it started from.
    free : tuple of str
        The fitted parameters (the drive's time constants among them are the drive's,
        :func:`pipeline.stages.fit.kept_drive`).
    identifiable : (n_free,) bool ndarray
        Which are identified.
    values : (n_free,) ndarray
        Their fitted values (SI).

    Returns
    -------
    params : BenchParameters
    comments : dict of str to str
        A note per parameter kept at its prior, for ``identified.toml``.
    """
    unseen = [(n, v) for n, ok, v in zip(free, identifiable, values, strict=True)
              if not ok and n not in DRIVE_TIME_CONSTANTS]
    keep = {n: getattr(prior, n) for n, _ in unseen}
    comments = {n: f"not identified by this campaign's data: the prior value is kept (the fit's value was "
                   f"{float(v):.4g}, which the data do not constrain)" for n, v in unseen}
    return fitted.with_values(**keep), comments


def kept_drive(res: FitResult, prior: Drive) -> tuple[Drive, dict[str, str]]:
    """The drive every later stage uses: ``prior`` with each identified drive time constant at its fitted value.

    Parameters
    ----------
    res : FitResult
        The fit.
    prior : Drive
        The campaign's drive (``bench.toml``).

    Returns
    -------
    drive : Drive
    comments : dict of str to str
        A comment per fitted key for ``identified.toml``: its interval, or why the prior value is kept.
    """
    keys: dict[str, Any] = {}
    comments = {}
    for n, v, lo, hi, ok in zip(res.free, res.values, res.ci_low, res.ci_high, res.identifiable, strict=True):
        if n not in DRIVE_TIME_CONSTANTS:
            continue
        if ok:
            keys[n] = float(v)
            comments[n] = f"identified from the closed-loop chirps, 95 % interval {lo:.4g}-{hi:.4g} s"
        else:
            comments[n] = (f"not identified by this campaign's data: the campaign's value is kept (the fit's value "
                           f"was {float(v):.4g} s)")
    return replace(prior, **keys), comments


class AnyFit(Protocol):
    """A campaign's fit on any bench: :class:`CampaignFit` or a described bench's ``BenchCampaignFit``."""

    @property
    def result(self) -> FitResult: ...               # noqa: D102 - the fit's result

    def bootstrap_interval(self) -> tuple[np.ndarray, np.ndarray] | None: ...  # noqa: D102 - or None


def parameter_rows(fit: AnyFit) -> list[dict[str, Any]]:
    """One row per free parameter of a campaign's fit.

    One row per free parameter: value, 95 % interval, identifiable, identified to within 10 % (both ends of
    the interval), sensitivity, the profile's cost rise [%] a decade down and up, and the bootstrap interval
    when there is one.

    Parameters
    ----------
    fit : CampaignFit or BenchCampaignFit
        A campaign's fit (on the paper's bench or a described one).

    Returns
    -------
    list of dict
        Values in SI (N m s/rad for a damping coefficient).
    """
    res = fit.result
    profile = res.profile if res.profile is not None else np.full((len(res.free), 2), np.nan)
    rows = [{"parameter": n, "value": float(v) if ok else "not identified", "ci95_low": float(lo) if ok else None,
             "ci95_high": float(hi) if ok else None,
             "identifiable": bool(ok), "within_10pct": bool(pr_ok), "sensitivity": float(sv),
             "cost_rise_down10_pct": 100 * float(pr[0]), "cost_rise_up10_pct": 100 * float(pr[1])}
            for n, v, lo, hi, ok, pr_ok, sv, pr in zip(res.free, res.values, res.ci_low, res.ci_high,
                                                       res.identifiable, res.precise, res.sensitivity, profile,
                                                       strict=True)]
    boot = fit.bootstrap_interval()
    if boot is not None:
        for r, a, b in zip(rows, *boot, strict=True):
            r["boot95_low"], r["boot95_high"] = float(a), float(b)
    return rows


#: Points of the fitted model's continuous curve over each FRF's fitted range (for the report's figure).
DENSE_POINTS = 600


def fit_arrays(res: FitResult, data: list[FitData], factors: list[np.ndarray],
               seen: Callable[[FitData, np.ndarray], np.ndarray], bootstrap: np.ndarray | None = None
               ) -> dict[str, np.ndarray]:
    """What ``model/fit.h5`` holds of a fit: values, intervals, correlation, flags, and each FRF fitted.

    Parameters
    ----------
    res : FitResult
        The fit (of Table 1's parameters or of a described bench's).
    data : list of FitData
        The FRFs it fitted (their chains with the estimator's bias).
    factors : list of ndarray
        The estimator's bias on each FRF's bins (empty: not corrected).
    seen : callable
        ``seen(d, freq)``: what the logging does to FRF ``d``'s model at ``freq`` [Hz] (the measurement
        chain, not the estimator: its bias is defined on the estimate's bins only).
    bootstrap : (n, n_free) ndarray, optional
        Refitted values over FRF resamples.

    Returns
    -------
    dict of str to ndarray
        ``values``, ``ci_low``/``ci_high`` (NaN where not identifiable), ``correlation``, ``identifiable``,
        ``sensitivity``, ``profile``, ``bootstrap``, and ``frf/<test>/<name>/`` ``freq``, ``measured``,
        ``fitted``, ``dense_freq``, ``dense_model`` (:data:`DENSE_POINTS`) and ``estimator_bias``.
    """
    # a parameter the data cannot see has no interval (its fitted value stays in "values", for the record)
    no = ~np.asarray(res.identifiable, dtype=bool)
    arrays: dict[str, np.ndarray] = {"values": res.values, "ci_low": np.where(no, np.nan, res.ci_low),
                                     "ci_high": np.where(no, np.nan, res.ci_high),
                                     "correlation": res.correlation, "identifiable": res.identifiable,
                                     "sensitivity": res.sensitivity}
    if res.profile is not None:
        arrays["profile"] = res.profile
    if bootstrap is not None:
        arrays["bootstrap"] = bootstrap
    for i, d in enumerate(data):
        key = f"frf/{d.test_id}/{d.name}"
        arrays.update({f"{key}/freq": d.freq, f"{key}/measured": d.H, f"{key}/fitted": model_of(res.params, d)})
        dense = np.geomspace(d.freq[0], d.freq[-1], DENSE_POINTS)
        arrays[f"{key}/dense_freq"] = dense
        arrays[f"{key}/dense_model"] = model_of(res.params, replace(d, freq=dense, H=dense, coherence=dense,
                                                                    chain=seen(d, dense)))
        if factors:
            arrays[f"{key}/estimator_bias"] = factors[i]
    return arrays
