"""Stage ``frf``: FRFs, coherence and validity bands of the chirp tests, with the model FRF beside.

``processed/NAME/tests/<id>.h5`` -> ``processed/NAME/frf/<id>.h5``; the estimate is
:func:`pipeline.signals.frfest.estimate_record`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import partial

from pipeline.errors import BenchcalError, SignalError
from pipeline.io.campaign import CampaignStore
from pipeline.model.responses import CHIRP_FRFS
from pipeline.records import TestRecord
from pipeline.signals.chain import MeasurementChain
from pipeline.signals.frfest import FrfResult, FrfSettings, estimate_bench_record, estimate_record
from pipeline.stages.base import Progress, StageOutcome


@dataclass(frozen=True)
class FrfStageSettings:
    """The estimator's settings, and an override of the logged hold rate of commanded inputs [Hz]."""

    estimate: FrfSettings = field(default_factory=FrfSettings)
    input_hold_hz: float | None = None


def run(store: CampaignStore, settings: FrfStageSettings = FrfStageSettings(), progress: Progress | None = None
        ) -> StageOutcome:
    """FRFs of every chirp test of an ingested campaign; other kinds are skipped, failures isolated."""
    ids = store.require_tests()
    bench = store.described_bench()             # None: the paper's bench (Eq. 1)
    chain = MeasurementChain.from_logger(store.logger_info())
    if settings.input_hold_hz is not None:
        chain = replace(chain, hold_hz=settings.input_hold_hz)
    estimate: Callable[[TestRecord], FrfResult]
    if bench is not None:                       # the description's model beside each estimate
        estimate = partial(estimate_bench_record, bench=bench, settings=settings.estimate, chain=chain)
    else:                                       # Eq. 1's, at the campaign's parameters, through its drive
        estimate = partial(estimate_record, params=store.prior_params(), settings=settings.estimate, chain=chain,
                           drive=store.prior_drive())
    out = StageOutcome()
    for i, tid in enumerate(ids):
        if progress:
            progress(tid, i, len(ids))
        try:
            rec = store.load_test(tid)
            if rec.kind not in CHIRP_FRFS:
                out.skipped.append(rec.test_id)
                continue
            r = estimate(rec)
            empty = [n for n, v in zip(r.names, r.valid, strict=True) if not v.any()]
            if len(empty) == len(r.names):
                msg = (f"test {tid!r}: no FRF has a valid bin ({', '.join(empty)}: the coherence stays below "
                       f"{r.settings['coherence_threshold']:.3g} over the chirp's band; a flat, cut or unexcited "
                       "record?)")
                raise SignalError(msg)
            if empty:
                out.warnings[tid] = [f"{n}: no valid bin (coherence below the threshold over the band)" for n in empty]
            out.written[rec.test_id] = store.save_frf(r, str(rec.provenance.get("source_sha256", "")))
        except BenchcalError as err:
            out.failed[tid] = str(err)
    out.note = f"{len(out.written)} FRF files"
    return out
