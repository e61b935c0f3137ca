"""Stage ``reproduce``: the paper's figures and numbers beside the model's.

Stage ``reproduce``: the model's versions of the paper's figures and its numbers beside the paper's
(:func:`pipeline.tune.calibration.paper_comparison`) -> ``reports/paper``, with a page to open
(``index.html`` and ``report.pdf``: the comparison, disagreements first, and every figure beside the paper's).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pipeline.io.analyses import save_modal, save_paper, save_sensitivity
from pipeline.io.config import load_params
from pipeline.model.params import TABLE3, GearPair
from pipeline.report import figures
from pipeline.report.html import render_html
from pipeline.report.paper import build_paper_document
from pipeline.report.render import prerender
from pipeline.report.typeset import render_pdf
from pipeline.stages.base import Progress
from pipeline.tune.analysis import MODAL_COLUMNS, PAPER_FAMILIES, default_sweep, modal_table, sensitivity_tables
from pipeline.tune.calibration import comparison_markdown, paper_comparison
from pipeline.tune.timecheck import delayed_step_check

COLUMNS = ["quantity", "paper", "model", "difference", "verdict"]


def analyse(params_file: Path | None, out: Path, progress: Progress | None = None) -> list[dict[str, Any]]:
    """Modal sweeps, sensitivity families, the Fig. 24 step and the comparison table, written to ``out``.

    ``progress``: ``(step, done, total)`` over the five steps.
    """
    step = progress or (lambda name, done, total: None)
    params = load_params(params_file)
    step("modal sweeps (Fig. 7-14)", 0, 5)
    rows = modal_table(params, default_sweep(), TABLE3)
    modal_figs = figures.modal_sweep_figures(rows)
    save_modal(out, rows, MODAL_COLUMNS)
    step("sensitivity families (Fig. 18-23)", 1, 5)
    doc, arrays, families = sensitivity_tables(params, parameters=PAPER_FAMILIES)
    family_figs = figures.family_figures(families)
    save_sensitivity(out, doc, arrays)
    step("the Fig. 24 step", 2, 5)
    tc = delayed_step_check(params, GearPair(5, 5), TABLE3)
    fig = figures.step_figure(tc.t, tc.omega6, tc.omega4_reduced, tc.T6,
                              "reference step, then a T1 step 2 s later (5th/5th, Table 3)")
    table = paper_comparison(params, rows, tc)
    step("drawing the figures", 3, 5)
    page = build_paper_document(table, {**modal_figs, **family_figs, "fig24_step.svg": fig})
    prerender(page)
    step("writing the page and its PDF", 4, 5)
    save_paper(out, table, COLUMNS, comparison_markdown(table), {**modal_figs, **family_figs, "fig24_step.svg": fig},
               page=(render_html(page), lambda path: render_pdf(page, path)))
    return table
