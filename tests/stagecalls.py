"""The stages called the way the tests use them: one line each over the stage contract
(``run(store, settings) -> StageOutcome``), returning what the tests look at."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from pipeline.identify.campaign import campaign_biases
from pipeline.identify.campaign import with_estimator_bias as _with_bias
from pipeline.identify.fit import FitData
from pipeline.io.campaign import CampaignStore
from pipeline.model.params import BenchParameters
from pipeline.signals.chain import MeasurementChain
from pipeline.signals.frfest import FrfSettings
from pipeline.stages import fit, frf, ingest, report, steps, validate
from pipeline.stages.base import StageOutcome


def store(processed: Path, report_dir: Path | None = None) -> CampaignStore:
    """The store of a processed campaign."""
    return CampaignStore.of_processed(processed, report_dir)


def ingest_campaign(raw: Path, processed_root: Path = Path("processed")) -> StageOutcome:
    """``benchcal ingest``."""
    return ingest.run(CampaignStore.at(raw, processed_root))


def frf_campaign(processed: Path, settings: FrfSettings | None = None, *, input_hold_hz: float | None = None
                 ) -> StageOutcome:
    """``benchcal frf``."""
    return frf.run(store(processed), frf.FrfStageSettings(settings or FrfSettings(), input_hold_hz))


def steps_campaign(processed: Path, *, settling_band: float = 0.02) -> tuple[StageOutcome, Path | None]:
    """``benchcal steps``: the outcome and ``steps.json`` (None without a step test)."""
    out = steps.run(store(processed), steps.StepsSettings(settling_band))
    return out, next(iter(out.written.values()), None)


def fit_stage(processed: Path, **kw: Any) -> tuple[Any, Path, np.ndarray | None]:
    """``benchcal fit``: the result, ``identified.toml`` and the bootstrap resamples."""
    out = fit.run(store(processed), fit.FitSettings(**kw))
    return out.value.result, out.written["identified"], out.value.bootstrap


def validate_campaign(processed: Path, *, params_file: Path | None = None,
                      requirements_file: Path | None = None) -> tuple[Any, Path]:
    """``benchcal validate``: the validation and ``validation.h5``."""
    out = validate.run(store(processed), validate.ValidateSettings(params_file, requirements_file))
    return out.value, out.written["validation"]


def read_validation(processed: Path) -> dict[str, Any]:
    """The validation's summary tables."""
    doc = store(processed).load_validation()
    assert doc is not None
    return doc


def report_campaign(processed: Path, out: Path) -> Any:
    """``benchcal report``: the :class:`~pipeline.stages.report.ReportResult`."""
    return report.run(store(processed, out)).value


def campaign_params(processed: Path) -> BenchParameters:
    """The parameters the campaign declares."""
    return store(processed).prior_params()


def chain_of(processed: Path) -> MeasurementChain:
    """The campaign's measurement chain."""
    return MeasurementChain.from_logger(store(processed).logger_info())


def load_fit_data(processed: Path) -> list[FitData]:
    """Every FRF of the campaign as fit data."""
    return fit.load_fit_data(store(processed))


def with_estimator_bias(processed: Path, data: list[FitData], params: BenchParameters
                        ) -> tuple[list[FitData], list[np.ndarray]]:
    """The fit data seen through the estimator at ``params``."""
    s = store(processed)
    ids = list(dict.fromkeys(d.test_id for d in data))
    biases = campaign_biases(params, {t: s.load_test(t) for t in ids}, {t: s.frf_settings(t) for t in ids},
                             chain_of(processed).hold_hz)
    return _with_bias(data, biases)
