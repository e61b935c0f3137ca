"""Stage ``report``: ``processed/NAME`` -> ``reports/NAME/index.html`` and ``reports/NAME/report.pdf``.

Loads what the other stages wrote, lays it out (:func:`pipeline.report.sections.build_document`) and renders
it as HTML and PDF.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from pipeline.errors import BenchcalError
from pipeline.io.benchfile import DEFAULT_BENCH, load_bench
from pipeline.io.campaign import CampaignStore
from pipeline.parallel import EarlyPool
from pipeline.report.benchreport import build_bench_document
from pipeline.report.html import render_html
from pipeline.report.render import prerender, warm_up
from pipeline.report.sections import CampaignResults, build_document
from pipeline.report.typeset import render_pdf
from pipeline.stages.base import Progress, StageOutcome


@dataclass(frozen=True)
class ReportResult:
    """The files written and what they hold."""

    html: Path
    pdf: Path
    pages: int
    sections: tuple[str, ...]
    figures: int


def load_bench_results(store: CampaignStore) -> CampaignResults:
    """What a described bench's report shows: its tests, FRFs, fit and calibration (the rest is the paper's)."""
    store.require_tests()
    return CampaignResults(
        label=str(store.processed), entries=store.entries(), logger=store.logger_info(), prior=None,
        frfs={tid: ({**store.frf_settings(tid), "segments": store.frf_segments(tid)}, store.load_frf(tid))
              for tid in store.frf_ids()},
        fit=store.load_fit(), tuning=store.load_tuning(), run=store.load_run(),
        records={tid: store.load_test(tid) for tid in store.frf_ids()}, bench=store.described_bench())


def load_results(store: CampaignStore) -> CampaignResults:
    """Everything the report shows, read through the store (a stage not run is None)."""
    store.require_tests()
    entries = store.entries()
    provenance = {}
    for e in entries:
        try:
            provenance[e["id"]] = store.load_provenance(e["id"])
        except BenchcalError:
            continue
    return CampaignResults(
        label=str(store.processed), entries=entries, logger=store.logger_info(), prior=store.prior_params(),
        frfs={tid: ({**store.frf_settings(tid), "segments": store.frf_segments(tid)}, store.load_frf(tid))
              for tid in store.frf_ids()},
        fit=store.load_fit(), modal=store.load_modal_rows(), sensitivity=store.load_sensitivity(),
        tuning=store.load_tuning(), tuning_grid=store.load_tuning_grid(),
        tuning_curves=store.load_tuning_curves(), validation=store.load_validation(),
        validation_arrays=store.load_validation_arrays(), run=store.load_run(),
        hil={e["id"]: store.load_test(e["id"]) for e in entries if e.get("kind") == "hil_maneuver"},
        records={tid: store.load_test(tid) for tid in store.frf_ids()},
        hil_compare=store.load_hil_compare(), steps=store.load_steps(), verdict=store.verdict(),
        recommendation=store.recommendation(),
        provenance=provenance,
        bench=load_bench(store.logger_info().get("campaign", {}).get("bench_model") or DEFAULT_BENCH))


def run(store: CampaignStore, settings: None = None, progress: Progress | None = None) -> StageOutcome:
    """Write the campaign's report; the value is a :class:`ReportResult`."""
    # the figure workers start first: they import matplotlib and warm up while this process loads the results
    with EarlyPool(warm=warm_up) as pool:
        if progress:
            progress("loading results", 0, 3)
        bench = store.described_bench()
        doc = build_document(load_results(store)) if bench is None else \
            build_bench_document(load_bench_results(store), bench)
        if progress:
            progress(f"rendering {len(doc.figures())} figures", 1, 3)
        prerender(doc, pool=pool)
    if progress:
        progress("writing the HTML and the PDF", 2, 3)
    html, pdf, pages = store.save_report(render_html(doc), lambda path: render_pdf(doc, path))
    r = ReportResult(html=html, pdf=pdf, pages=pages, sections=tuple(s.key for s in doc.sections),
                     figures=len(doc.figures()))
    return StageOutcome(written={"html": html, "pdf": pdf}, value=r, note=f"{r.figures} figures, {r.pages} PDF pages")
