"""The cross-campaign index as a document: one row per campaign, the identified bench's trends, and its drift."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.figure import Figure

from pipeline import __version__
from pipeline.identify.drift import Z95
from pipeline.report.document import Document, FigureBlock, Link, Paragraph, Section, Table

if TYPE_CHECKING:
    from pipeline.records import CampaignSummary

#: The index's columns before the requirements' margins (``margin_<metric>``, in the order first seen).
INDEX_COLUMNS = ["campaign", "date", "dated_by", "tests", "pairs", "verdict", "kp", "ki", "kd", "tf", "recommended",
                 "identified", "drift"]


def margin_names(summaries: list[CampaignSummary]) -> list[str]:
    """The requirements any campaign was validated against, in the order first seen."""
    return list(dict.fromkeys(m for s in summaries for m in s.margins))


def _gains_text(g: dict[str, float]) -> str:
    """The gains as the recommendation stores them (rounded to the drive's digits, printed in full)."""
    return f"Kp {g['kp']:.15g}, Ki {g['ki']:.15g}, Kd {g['kd']:.15g}, tF {g['tf']:.15g}"


def index_rows(summaries: list[CampaignSummary], links: dict[str, str | None], drift: list[dict[str, Any]]
               ) -> list[dict[str, Any]]:
    """One row per campaign (plain values, for the CSV and JSON; the page links the name to its report)."""
    rows = []
    metrics = margin_names(summaries)
    for s in summaries:
        flags = [f"{d['coefficient']} {d['change_pct']:+.1f} % (z {d['z']:+.1f})" for d in drift
                 if d["campaign"] == s.name and d["flagged"]]
        verdict = "not validated" if s.passed is None else ("met" if s.passed else "not met: " + ", ".join(s.failed))
        ident = s.identified.identified() if s.identified is not None else {}
        row: dict[str, Any] = {
            "campaign": s.name, "date": s.date,
            "dated_by": {"manifest": "manifest", "logs": "logs' start"}.get(s.date_source or ""),
            "tests": s.tests, "pairs": " ".join(s.pairs), "verdict": verdict,
            **(s.gains or {"kp": None, "ki": None, "kd": None, "tf": None}),
            "recommended": "; ".join(f"{p}: {_gains_text(g)}" for p, g in s.recommended.items()) or None,
            "identified": None if s.identified is None else f"{len(ident)} of {len(s.identified.names)}",
            "drift": "; ".join(flags) or None, "report": links.get(s.name),
            **{f"margin_{m}": s.margins.get(m) for m in metrics}}
        if s.passed is not None or flags:
            row["passed"] = bool(s.passed) and not flags
        rows.append(row)
    return rows


def index_columns(rows: list[dict[str, Any]]) -> list[str]:
    """The CSV's columns: the fixed ones, the report's link and every margin."""
    margins = list(dict.fromkeys(k for r in rows for k in r if k.startswith("margin_")))
    return [*INDEX_COLUMNS, "report", *margins]


def _labels(summaries: list[CampaignSummary]) -> list[str]:
    return [s.name + (f"\n{s.date}" if s.date else "") for s in summaries]


def trend_figure(summaries: list[CampaignSummary], reference: str) -> Figure:
    """Each coefficient any campaign identified against the campaign (oldest first), with its 95 % interval."""
    names = list(dict.fromkeys(n for s in summaries if s.identified for n in s.identified.identified()))
    cols = 3
    nrows = max(1, -(-len(names) // cols))
    fig = Figure(figsize=(11, 2.6 * nrows + 0.6), layout="constrained")
    axes = np.atleast_1d(fig.subplots(nrows, cols, squeeze=False).ravel())
    x = np.arange(len(summaries))
    for ax, name in zip(axes, names, strict=False):
        v, lo, hi = np.full(x.size, np.nan), np.full(x.size, np.nan), np.full(x.size, np.nan)
        for i, s in enumerate(summaries):
            if s.identified is None or name not in s.identified.identified():
                continue
            j = s.identified.names.index(name)
            v[i] = s.identified.values[j]
            half = Z95 * s.identified.log_se[j]
            lo[i], hi[i] = v[i] * np.exp(-half), v[i] * np.exp(half)
        ok = np.isfinite(v)
        ax.errorbar(x[ok], v[ok], yerr=[v[ok] - lo[ok], hi[ok] - v[ok]], fmt="o-", capsize=3, lw=1)
        ref = [i for i, s in enumerate(summaries) if s.name == reference]
        if ref and ok[ref[0]]:
            ax.axhspan(lo[ref[0]], hi[ref[0]], color="C0", alpha=0.12, lw=0)
        ax.set(title=name, ylabel="N m s/rad")
        ax.grid(True, alpha=0.3)
    _campaign_ticks(axes[: len(names)], summaries, cols)
    for ax in axes[len(names):]:
        ax.set_visible(False)
    return fig


def _campaign_ticks(axes: Any, summaries: list[CampaignSummary], cols: int) -> None:
    """Campaign names (and dates) under the bottom row of axes only, at most 12 of them."""
    x = np.arange(len(summaries))
    step = max(1, -(-len(summaries) // 12))
    labels = _labels(summaries)
    for i, ax in enumerate(axes):
        ax.set_xticks(x[::step], [labels[j] for j in x[::step]] if i >= len(axes) - cols else [], fontsize=7,
                      rotation=90 if len(summaries) > 6 else 0)


def margin_figure(summaries: list[CampaignSummary]) -> Figure:
    """Each requirement's worst relative margin (positive: met) against the campaign, oldest first."""
    fig = Figure(figsize=(10, 4), layout="constrained")
    ax = fig.subplots()
    x = np.arange(len(summaries))
    for name in margin_names(summaries):
        y = np.array([s.margins.get(name, np.nan) for s in summaries], dtype=float)
        ax.plot(x, y, "o-", label=name)
    ax.axhline(0.0, color="k", lw=0.8)
    _campaign_ticks([ax], summaries, 1)
    ax.set(ylabel="relative margin (positive: met)", title="Requirement margins with the drive's gains")
    ax.legend(fontsize=7, ncols=2)
    ax.grid(True, alpha=0.3)
    return fig


#: In the PDF, the drift and modal tables hold the flagged rows and at least this many of the largest.
PDF_ROWS = 20


def build_index_document(summaries: list[CampaignSummary], rows: list[dict[str, Any]], reference: CampaignSummary,
                         threshold: float, drift: list[dict[str, Any]], joint: list[dict[str, Any]],
                         modal: list[dict[str, Any]], *, brief: bool = False,
                         figures: list[FigureBlock] | None = None, reference_why: str = "") -> Document:
    """The index page: campaigns, identified coefficients, trends and drift.

    ``brief`` (the PDF): the drift and modal tables keep the flagged rows and the :data:`PDF_ROWS` largest;
    ``drift.csv`` and the HTML page hold them all.  ``figures``: another index document's figures (built and
    rendered once for both), else they are built here.
    """
    doc = Document(title="benchcal: campaigns at a glance",
                   subtitle=f"{len(summaries)} campaigns - reference {reference.name} - benchcal {__version__}")
    metrics = margin_names(summaries)
    doc.sections += [_campaigns_section(summaries, rows, reference, threshold, drift, metrics, reference_why),
                     _identified_section(summaries, reference, metrics, figures),
                     _drift_section(drift, joint, modal, reference, brief=brief)]
    return doc


def _campaigns_section(summaries: list[CampaignSummary], rows: list[dict[str, Any]], reference: CampaignSummary,
                       threshold: float, drift: list[dict[str, Any]], metrics: list[str], why: str) -> Section:
    """The index's first section: one row per campaign, and the drift flags in words."""
    flags = [d for d in drift if d["flagged"]]
    s = Section("campaigns", "Campaigns")
    s.add(Paragraph(
        f"{len(summaries)} campaigns, the dated ones oldest first, then the undated ones by name. Drift is judged "
        f"against {reference.name} ({why or 'the reference'}): a coefficient is "
        f"flagged when its change exceeds {threshold:g} combined standard errors. "
        + (f"{len(flags)} flag(s): " + "; ".join(f"{d['campaign']} {d['coefficient']} ({d['change_pct']:+.1f} %, "
                                                  f"z {d['z']:+.1f})" for d in flags) + "."
           if flags else "No coefficient has drifted beyond that.")))
    shown = [{**r, "campaign": Link(r["campaign"], r["report"])} for r in rows]
    s.add(Table([*INDEX_COLUMNS, *[f"margin_{m}" for m in metrics]], shown,
                [*["campaign", "date", "dated by", "tests", "gear pairs", "verdict", "Kp [N m/(rad/s)]",
                   "Ki [N m/rad]", "Kd [N m/(rad/s^2)]", "tF [s]", "recommended", "identified", "drift flags"],
                 *[f"margin {m}" for m in metrics]],
                caption="One row per campaign; the name links to the "
                        "campaign's report", interactive=True))
    return s


def _identified_section(summaries: list[CampaignSummary], reference: CampaignSummary, metrics: list[str],
                        figures: list[FigureBlock] | None) -> Section:
    """The identified coefficients per campaign with their 95 % intervals, and the trend figures."""
    s = Section("identified", "Identified damping")
    names = list(dict.fromkeys(n for c in summaries if c.identified for n in c.identified.names))
    ident_rows = []
    for c in summaries:
        row: dict[str, Any] = {"campaign": c.name}
        for n in names:
            if c.identified is None or n not in c.identified.names:
                row[n] = None
                continue
            j = c.identified.names.index(n)
            v, se = c.identified.values[j], c.identified.log_se[j]
            row[n] = (f"{v:.4g} [{v * np.exp(-Z95 * se):.4g}, {v * np.exp(Z95 * se):.4g}]" if se == se
                      else "not identified")
        ident_rows.append(row)
    s.add(Table(["campaign", *names], ident_rows, caption="Identified coefficients [N m s/rad] with their 95 % "
                "intervals", interactive=True))
    if figures is None:
        figures = [FigureBlock(trend_figure(summaries, reference.name),
                               f"Each coefficient against the campaign (oldest first), with its 95 % interval; "
                               f"the band is the reference {reference.name}'s interval.")]
        if metrics:
            figures.append(FigureBlock(margin_figure(summaries),
                                       "Each requirement's worst relative margin per campaign."))
    for block in figures:
        s.add(block)
    return s


def _drift_section(drift: list[dict[str, Any]], joint: list[dict[str, Any]], modal: list[dict[str, Any]],
                   reference: CampaignSummary, *, brief: bool) -> Section:
    """Each coefficient's change against the reference, the joint test, and the largest modal shifts."""
    flags = [d for d in drift if d["flagged"]]
    s = Section("drift", f"Drift against {reference.name}")
    s.add(Paragraph(
        "z is the change of the log estimate over the standard error of the difference, sqrt(se_ref^2 + se^2): "
        "two campaigns are independent experiments, so their covariances add. The joint test uses the "
        "correlation within each campaign: d^2 = D^T (S_ref + S)^-1 D over the coefficients both identify, "
        "chi-square with that many degrees of freedom."))
    # flagged first, then the judged ones by |z|, then those not judged (no interval on one side)
    ranked = sorted(drift, key=lambda r: (not r["flagged"], r["z"] is None, -abs(r["z"] or 0.0)))
    keep = max(PDF_ROWS, len(flags)) if brief else len(ranked)
    more = f"; the {keep} largest of {len(ranked)} rows (drift.csv has them all)" if keep < len(ranked) else ""
    s.add(Table(["campaign", "coefficient", "reference", "value", "change_pct", "z", "flagged", "note"],
                ranked[:keep], ["campaign", "coefficient", "reference [N m s/rad]", "value [N m s/rad]", "change [%]",
                                "z", "flagged", "note"],
                caption=f"Each coefficient against the reference (flagged rows first, highlighted{more})",
                interactive=True))
    s.add(Table(["campaign", "coefficients", "d2", "p_value"], joint,
                caption="The joint change of the coefficients both campaigns identify"))
    if modal:
        top = sorted(modal, key=lambda r: -abs(r["shift_pct"]))[:PDF_ROWS if brief else 60]
        s.add(Table(["campaign", "gears", "loop", "mode", "reference_mode", "mac", "f_reference_hz", "f_hz",
                     "shift_hz", "shift_pct"], top,
                    caption="The largest shifts of the natural frequencies (each mode paired with the reference's "
                            "mode of the same pair and loop whose shape is closest, MAC >= 0.8)", interactive=True))
    return s
