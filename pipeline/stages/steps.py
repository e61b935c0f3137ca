"""Stage ``steps``: step metrics of the step tests -> ``processed/NAME/steps.json``.

The metrics are :func:`pipeline.signals.stepinfo.record_step_metrics`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from pipeline.errors import BenchcalError, ConfigError
from pipeline.io.campaign import CampaignStore
from pipeline.signals.stepinfo import STEP_KINDS, record_step_metrics
from pipeline.stages.base import Progress, StageOutcome


@dataclass(frozen=True)
class StepsSettings:
    """Settings of the step metrics: the settling band, a fraction of the step in (0, 1)."""

    settling_band: float = 0.02

    def __post_init__(self) -> None:
        """Check the band."""
        if not 0.0 < self.settling_band < 1.0:
            msg = f"settling band: expected a fraction in (0, 1), got {self.settling_band}"
            raise ConfigError(msg)


def run(store: CampaignStore, settings: StepsSettings = StepsSettings(), progress: Progress | None = None
        ) -> StageOutcome:
    """Metrics of every step test of an ingested campaign, written to ``steps.json`` (the outcome's value)."""
    out = StageOutcome()
    results: dict[str, dict[str, Any]] = {}
    for tid, rec in store.iter_tests():
        try:
            if isinstance(rec, BenchcalError):
                raise rec
            if rec.kind not in STEP_KINDS:
                out.skipped.append(rec.test_id)
                continue
            results[rec.test_id] = record_step_metrics(rec, settling_band=settings.settling_band)
        except BenchcalError as err:
            out.failed[tid] = str(err)
    if not results:
        out.note = "no step test"
        return out
    doc = {"settling_band": settings.settling_band, "tests": results}
    path = store.save_steps(doc)
    out.written = dict.fromkeys(results, path)
    out.note, out.value = f"{len(results)} step tests", doc
    return out
