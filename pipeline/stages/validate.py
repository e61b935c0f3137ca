"""Stage ``validate``: the experiment against the model -> ``processed/NAME/validation.h5``.

The checks are :mod:`pipeline.validate.checks`: FRFs against the model (exact and as the estimator sees
it), Table 2 on the measured FRFs, step tests against their simulation, and linearity findings.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipeline.errors import BenchcalError, ConfigError
from pipeline.io.campaign import CampaignStore
from pipeline.io.config import load_drive, load_params, load_requirements
from pipeline.model.drive import Drive
from pipeline.model.params import BenchParameters
from pipeline.model.responses import CHIRP_FRFS
from pipeline.records import TestRecord
from pipeline.signals.benchtest import simulate_record
from pipeline.signals.chain import MeasurementChain
from pipeline.signals.frfest import estimator_bias
from pipeline.signals.stepinfo import STEP_KINDS
from pipeline.stages.base import Progress, StageOutcome
from pipeline.validate.checks import TestCheck, check_frf_test, check_step_test, combine, linearity_findings


@dataclass(frozen=True)
class ValidateSettings:
    """Settings of the validate stage.

    The model's parameter file (None: the campaign's best, see
    :meth:`~pipeline.io.campaign.CampaignStore.model_params_file`), the requirements file (None: Table 2) and the
    drive file (None: the campaign's ``bench.toml`` ``[drive]``, else the ideal drive): the model's requirement
    values are those of the loop through it.
    """

    params_file: Path | None = None
    requirements_file: Path | None = None
    drive_file: Path | None = None


def _check(store: CampaignStore, rec: TestRecord, params: BenchParameters, chain: MeasurementChain,
           frf_ids: set[str], drive: Drive) -> list[TestCheck]:
    if rec.kind in CHIRP_FRFS and rec.test_id not in frf_ids:
        msg = f"test {rec.test_id!r}: no FRF file (run 'benchcal frf' first)"
        raise ConfigError(msg)
    sim, m = simulate_record(rec, params, chain.hold_hz, drive)
    if rec.kind in CHIRP_FRFS:
        frf_settings = store.frf_settings(rec.test_id)
        bias = estimator_bias(rec, params, frf_settings, chain.hold_hz, (sim, m), drive=drive)
        first = check_frf_test(rec, store.load_frf(rec.test_id), bias, params, chain, frf_settings, drive)
    else:
        first = check_step_test(rec, sim, m)
    return [first, TestCheck(findings=tuple(linearity_findings(rec, sim, m)))]


def run(store: CampaignStore, settings: ValidateSettings = ValidateSettings(), progress: Progress | None = None
        ) -> StageOutcome:
    """Validate a processed campaign and write ``validation.h5``; one test's failure is recorded and the others go on.

    The value is the :class:`~pipeline.validate.checks.Validation`.
    """
    store.require_tests()
    params_file = settings.params_file if settings.params_file is not None else store.model_params_file()
    params, req = load_params(params_file), load_requirements(settings.requirements_file)
    drive = load_drive(settings.drive_file) if settings.drive_file else store.drive()
    chain = MeasurementChain.from_logger(store.logger_info())
    frf_ids = set(store.frf_ids())
    checks: list[TestCheck] = []
    failed: dict[str, str] = {}
    entries: dict[str, Any] = {}
    for tid, rec in store.iter_tests():
        try:
            if isinstance(rec, BenchcalError):
                raise rec
            entries[tid] = rec.entry
            if rec.kind in CHIRP_FRFS or rec.kind in STEP_KINDS:
                checks += _check(store, rec, params, chain, frf_ids, drive)
        except BenchcalError as err:
            failed[tid] = str(err)
    v = combine(store.params_source(params_file), params, req, checks, failed, entries, drive)
    path = store.save_validation(dict(v.arrays), v.summary())
    bad = sorted({r["metric"] for r in v.requirements if not r["passed"]})
    note = "every requirement passed" if v.passed else "requirements failed: " + ", ".join(bad)
    return StageOutcome(written={"validation": path, "summary": store.validation_summary_path}, failed=dict(failed),
                        note=note, value=v)
