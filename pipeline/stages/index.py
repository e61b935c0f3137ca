"""``benchcal index`` (and ``benchcal run`` over several campaigns): many processed campaigns at a glance.

Loads each campaign's results through its store, then computes the drift of the identified bench against
a reference campaign (:mod:`pipeline.identify.drift`) and writes ``reports/index.html``, ``index.pdf``,
``index.csv``, ``index.json`` and ``drift.csv`` (:func:`pipeline.io.indexfiles.save_index`).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pipeline.errors import BenchcalError, ConfigError
from pipeline.identify.drift import DRIFT_THRESHOLD, IdentifiedSet, drift_rows
from pipeline.io.campaign import CampaignStore
from pipeline.model.params import campaign_pairs
from pipeline.records import CampaignSummary


def summarise(store: CampaignStore) -> CampaignSummary:
    """A campaign's summary from its processed results (what has not run is None or empty)."""
    info = store.logger_info()
    if not info:
        msg = f"{store.processed}: not a processed campaign (no logger.json; run benchcal ingest first)"
        raise ConfigError(msg)
    camp = info.get("campaign", {})
    entries = store.entries()
    pairs, closed, gains = campaign_pairs(entries)
    verdict = store.verdict()
    rec = store.recommendation()
    fit = store.load_fit()
    if fit is not None:
        store.model_params()              # identified.toml beside fit.h5: readable, finite, in range
    date, source = camp.get("date"), "manifest"
    if date is None and info.get("log_start_utc"):
        date, source = str(info["log_start_utc"])[:10], "logs"
    return CampaignSummary(
        name=str(camp.get("name") or store.name), date=None if date is None else str(date), folder=store.processed,
        date_source=None if date is None else source,
        report=store.html_path if store.has_report() else None, tests=len(entries), pairs=[str(p) for p in pairs],
        gains={"kp": gains.kp, "ki": gains.ki, "kd": gains.kd, "tf": gains.tf} if closed else None,
        recommended={p["pair"]: p["recommended"]["gains"] for p in rec["pairs"]
                     if (p.get("recommended") or {}).get("gains") and p["pair"] in [str(c) for c in closed]},
        passed=verdict.get("passed"), failed=sorted({r["metric"] for r in verdict.get("failed", [])}),
        margins=dict(verdict.get("margins", {})), identified=None if fit is None else IdentifiedSet.from_fit(*fit),
        modal=store.load_modal_rows() or [])


def ordered(summaries: list[CampaignSummary]) -> list[CampaignSummary]:
    """Dated campaigns oldest first, then the undated ones by name."""
    return sorted(summaries, key=lambda s: (s.date is None, s.date or "", s.name))


def choose_reference(summaries: list[CampaignSummary], reference: str | None, today: str
                     ) -> tuple[CampaignSummary, str]:
    """The campaign drift is judged against, and why it is that one.

    ``--reference`` when given; else the oldest campaign dated no later than ``today`` (an ISO date: a date
    in the future is a typing error or a clock's, not a baseline); else the first by name.
    """
    names = [s.name for s in summaries]
    if reference is not None:
        if reference not in names:
            msg = f"--reference: expected one of the campaigns {', '.join(names)}, got {reference!r}"
            raise ConfigError(msg)
        return summaries[names.index(reference)], "named by --reference"
    future = [s.name for s in summaries if s.date is not None and s.date[:10] > today]
    dated = [s for s in ordered(summaries) if s.date is not None and s.name not in future]
    later = f"; {', '.join(future)} dated after today ({today}), not taken" if future else ""
    if dated:
        how = " from its logs' start time" if dated[0].date_source == "logs" else ""
        return dated[0], f"the oldest dated campaign ({dated[0].date}{how}){later}"
    first = sorted(summaries, key=lambda s: s.name)[0]
    return first, f"no campaign dated by today: the first by name{later}"


@dataclass(frozen=True)
class IndexResult:
    """The index's files, its rows and the drift flags (campaign, coefficient, z)."""

    files: list[Path]
    rows: list[dict[str, Any]]
    drift: list[dict[str, Any]]
    reference: str
    flags: list[tuple[str, str, float]]
    unreadable: list[tuple[Path, str]] = field(default_factory=list)
    #: why the reference is the one it is
    reference_why: str = ""
    #: the campaigns of the index this one replaced that are not in it
    replaced: list[str] = field(default_factory=list)


def _readable(processed: list[Path], reports: Path, progress: Any
              ) -> tuple[list[CampaignSummary], list[tuple[Path, str]]]:
    """The summaries of the campaigns that read, oldest first, and those that do not, each with the reason."""
    from pipeline.io.indexfiles import campaign_folders

    folders, unreadable = campaign_folders(processed)
    summaries = []
    for i, f in enumerate(folders):
        if progress is not None:              # as each campaign starts: the bar counts those read before it
            progress(f.name, i, len(folders))
        try:
            summaries.append(summarise(CampaignStore.of_processed(f, reports / f.name)))
        except BenchcalError as err:          # named, left out of the trends, the others go on
            unreadable.append((f, str(err)))
    if progress is not None:
        progress("every campaign read", len(folders), len(folders))
    if not summaries:
        msg = f"no readable campaign: {unreadable[0][0]}: {unreadable[0][1]}"
        raise ConfigError(msg)
    return ordered(summaries), unreadable


def build_index(processed: list[Path], out: Path, *, reports: Path | None = None, reference: str | None = None,
                threshold: float = DRIFT_THRESHOLD, progress: Any = None) -> IndexResult:
    """The index over the processed campaigns ``processed``, written to the folder ``out`` (e.g. ``reports``).

    ``reports``: the root of the campaign reports the index links to (``reports/NAME/index.html``; default
    ``out``).
    """
    from pipeline.io.indexfiles import indexed_campaigns, save_index
    from pipeline.report.index import build_index_document, index_columns, index_rows
    from pipeline.report.render import prerender
    from pipeline.report.typeset import render_pdf

    if threshold <= 0:
        msg = f"--drift-threshold: expected a significance > 0, got {threshold!r}"
        raise ConfigError(msg)
    summaries, unreadable = _readable(processed, Path(reports or out), progress)
    ref, why = choose_reference(summaries, reference, time.strftime("%Y-%m-%d"))
    replaced = [n for n in indexed_campaigns(Path(out)) if n not in {s.name for s in summaries}]
    coeff, joint, modal = drift_rows(summaries, ref, threshold)
    links = {s.name: os.path.relpath(s.report, Path(out)) if s.report else None for s in summaries}
    rows = index_rows(summaries, links, coeff)
    doc = build_index_document(summaries, rows, ref, threshold, coeff, joint, modal, reference_why=why)
    # the PDF's document shares the page's figures: each is drawn once, in both formats
    brief = build_index_document(summaries, rows, ref, threshold, coeff, joint, modal, brief=True,
                                 figures=doc.figures(), reference_why=why)
    prerender(doc)
    files = save_index(Path(out), doc, lambda path: render_pdf(brief, path), rows, index_columns(rows), coeff,
                       {"reference": ref.name, "reference_why": why, "threshold": threshold, "campaigns": rows,
                        "drift": coeff, "joint": joint, "modal_shift": modal})
    flags = [(r["campaign"], r["coefficient"], float(r["z"])) for r in coeff if r["flagged"]]
    return IndexResult(files, rows, coeff, ref.name, flags, unreadable, why, replaced)
