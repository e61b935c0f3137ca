"""Stage ``fit``: ``processed/NAME/frf`` -> ``processed/NAME/model/identified.toml`` and ``fit.h5``.

The fit is :func:`pipeline.identify.campaign.fit_campaign` (two passes: the second corrects the
estimator's bias).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

from pipeline.errors import ConfigError
from pipeline.identify.benchcampaign import LoggedTest, fit_bench_campaign, identified_values
from pipeline.identify.campaign import fit_arrays, fit_campaign, fit_data, kept_drive, kept_priors
from pipeline.identify.fit import PRECISE_HALF_WIDTH, FitData, misfit_text
from pipeline.io.campaign import CampaignStore
from pipeline.model.bench import Bench
from pipeline.model.drive import DRIVE_TIME_CONSTANTS
from pipeline.model.params import DAMPING_KEYS
from pipeline.model.responses import CHIRP_FRFS
from pipeline.signals.chain import MeasurementChain
from pipeline.signals.frfest import logged_factor
from pipeline.stages.base import Progress, StageOutcome


@dataclass(frozen=True)
class FitSettings:
    """Settings of the fit stage.

    Settings of the fit: the free parameters, the tests (None: every chirp test), the global stage's random starts and
    seed, bootstrap resamples, and whether the second pass corrects the estimator's bias.
    """

    free: tuple[str, ...] = DAMPING_KEYS
    tests: tuple[str, ...] | None = None
    n_starts: int = 12
    seed: int = 0
    n_bootstrap: int = 0
    correct_estimator: bool = True
    #: drive time constants to estimate beside ``free`` (:data:`~pipeline.identify.fit.DRIVE_TIME_CONSTANTS`)
    drive_params: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        """Check the drive keys (a one-line error naming the option)."""
        bad = [k for k in self.drive_params if k not in DRIVE_TIME_CONSTANTS]
        if bad:
            msg = f"--drive-params: expected some of {', '.join(DRIVE_TIME_CONSTANTS)}, got {bad[0]!r}"
            raise ConfigError(msg)
        both = set(self.drive_params) & set(self.free)
        if both:
            msg = f"--drive-params: {sorted(both)[0]!r} is already in --free"
            raise ConfigError(msg)


def _frf_tests(store: CampaignStore, tests: tuple[str, ...] | None) -> list[str]:
    """The tests with FRFs to fit: every one, or ``tests`` (each of which must have FRFs)."""
    ids = store.frf_ids()
    if tests:
        missing = set(tests) - set(ids)
        if missing:
            msg = f"{store.processed}: no FRF for test {sorted(missing)[0]!r} (run 'benchcal frf' first)"
            raise ConfigError(msg)
        ids = [i for i in ids if i in tests]
    if not ids:
        msg = f"{store.processed}: no FRFs (run 'benchcal frf' first)"
        raise ConfigError(msg)
    return ids


def _fit_data_of(store: CampaignStore, frf_settings: dict[str, dict[str, Any]], chain: MeasurementChain
                 ) -> list[FitData]:
    drive = store.prior_drive()                 # the closed-loop tests ran through the campaign's drive
    return [d for tid, s in frf_settings.items()
            for d in fit_data(tid, store.load_entry(tid), store.load_frf(tid), s, chain, drive)]


def load_fit_data(store: CampaignStore, tests: tuple[str, ...] | None = None) -> list[FitData]:
    """Every FRF of the campaign's chirp tests (or of ``tests``), restricted to its valid bins."""
    frf_settings = {tid: store.frf_settings(tid) for tid in _frf_tests(store, tests)}
    return _fit_data_of(store, frf_settings, MeasurementChain.from_logger(store.logger_info()))


def run(store: CampaignStore, settings: FitSettings = FitSettings(), progress: Progress | None = None
        ) -> StageOutcome:
    """Fit the campaign and write ``model/identified.toml`` and ``model/fit.h5``.

    Fit the campaign and write ``model/identified.toml`` and ``model/fit.h5``; the value is the
    :class:`~pipeline.identify.campaign.CampaignFit`.
    """
    if settings.tests is None and not store.frf_ids() and store.require_tests() and \
            not any(e.get("kind") in CHIRP_FRFS for e in store.entries()):
        return StageOutcome(note="no FRF (no chirp test): nothing to fit")
    bench = store.described_bench()
    if bench is not None:
        return _fit_described(store, bench, settings, progress)
    frf_settings = {tid: store.frf_settings(tid) for tid in _frf_tests(store, settings.tests)}
    chain = MeasurementChain.from_logger(store.logger_info())
    data = _fit_data_of(store, frf_settings, chain)
    records = ({tid: store.load_test(tid) for tid in dict.fromkeys(d.test_id for d in data)}
               if settings.correct_estimator else None)
    fit = fit_campaign(data, store.prior_params(), free=settings.free + settings.drive_params, records=records,
                       frf_settings=frf_settings if records else None, hold_hz=chain.hold_hz,
                       n_starts=settings.n_starts, seed=settings.seed, n_bootstrap=settings.n_bootstrap,
                       progress=progress)
    res = fit.result
    attrs = {"free": ", ".join(res.free), "cost": res.cost, "n_residuals": res.n_residuals,
             "n_evaluations": res.n_evaluations, "per_frf_json": json.dumps(res.per_frf),
             "starts_json": json.dumps(res.starts),
             "estimator_bias": "corrected at the first fit's optimum" if fit.correct_estimator else "not corrected",
             "drive_prior_json": json.dumps(store.prior_drive().to_mapping())}
    model, comments = kept_priors(res.params, store.prior_params(), res.free, res.identifiable, res.values)
    drive, drive_comments = kept_drive(res, store.prior_drive())
    arrays = fit_arrays(res, fit.data, fit.factors, lambda d, f: chain.through(d.drive).response(f, d.input, d.output),
                        fit.bootstrap)
    toml, h5 = store.save_fit(model, arrays, attrs, comments | drive_comments, drive)
    n_id, n_precise = int(res.identifiable.sum()), int(res.precise.sum())
    warnings: dict[str, list[str]] = {}
    for p in res.per_frf:
        if p.get("misfit"):
            warnings.setdefault(p["test_id"], []).append(misfit_text(p["name"], p["misfit"]))
    return StageOutcome(written={"identified": toml, "fit": h5}, value=fit, warnings=warnings,
                        note=f"{n_id} of {len(res.free)} parameters identifiable ({n_precise} to within "
                             f"{100 * PRECISE_HALF_WIDTH:.0f} %), cost {res.cost:.4g}")


def _fit_described(store: CampaignStore, bench: Bench, settings: FitSettings, progress: Progress | None
                   ) -> StageOutcome:
    """The fit of a campaign on a described bench (:func:`pipeline.identify.benchcampaign.fit_bench_campaign`)."""
    if settings.drive_params:
        msg = f"--drive-params: the drive of a described bench ({bench.name!r}) is not estimated yet"
        raise ConfigError(msg)
    chain = MeasurementChain.from_logger(store.logger_info())
    tests = {tid: LoggedTest(store.load_entry(tid), store.load_frf(tid), store.frf_settings(tid), store.load_test(tid))
             for tid in _frf_tests(store, settings.tests)}
    fit = fit_bench_campaign(bench, tests, chain, free=None if settings.free == DAMPING_KEYS else settings.free,
                             n_starts=settings.n_starts, seed=settings.seed, progress=progress)
    res = fit.result
    attrs = {"free": ", ".join(res.free), "cost": res.cost, "n_residuals": res.n_residuals, "bench": bench.name,
             "n_evaluations": res.n_evaluations, "per_frf_json": json.dumps(res.per_frf),
             "starts_json": json.dumps(res.starts), "estimator_bias": "corrected at the description's damping",
             "held": ", ".join(fit.held)}
    seen = {d.test_id: tests[d.test_id].record for d in fit.data}
    arrays = fit_arrays(res, fit.data, fit.factors,
                        lambda d, f: logged_factor(chain, seen[d.test_id], d.input, d.output, f))
    toml, h5 = store.save_bench_fit(bench.name, *identified_values(bench, res, fit.held), arrays, attrs)
    n_id = int(res.identifiable.sum())
    return StageOutcome(written={"identified": toml, "fit": h5}, value=fit,
                        warnings={"campaign": fit.notes} if fit.notes else {},
                        note=f"{n_id} of {len(res.free)} parameters identifiable, cost {res.cost:.4g}")
