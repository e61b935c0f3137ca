"""Writers of the model analyses' result folders: modal, sensitivity, tuning and the paper comparison.

Each takes the folder (a campaign's ``processed/NAME/<analysis>`` or any folder the CLI names) and the
results, and returns the files written.  Figures are drawn by the report layer; :func:`save_figures` saves
those a stand-alone command writes beside its tables.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from pipeline.io.atomic import atomic_path, write_text_atomic
from pipeline.io.results import save_figure, write_arrays_h5, write_csv_rows, write_json


def save_figures(folder: Path, figures: dict[str, Any]) -> list[Path]:
    """Save figures by file name (``NAME.svg``) in ``folder`` (each checked to stay inside it)."""
    from pipeline.io.guard import inside

    return [save_figure(fig, inside(folder, Path(folder) / name)) for name, fig in figures.items()]


def save_modal(folder: Path, rows: list[dict[str, Any]], columns: list[str]) -> list[Path]:
    """``modal.csv``."""
    return [write_csv_rows(Path(folder) / "modal.csv", rows, columns)]


def save_sensitivity(folder: Path, doc: dict[str, Any], arrays: dict[str, np.ndarray]) -> list[Path]:
    """``sensitivity.json`` (metrics) and ``sensitivity.h5`` (curves)."""
    return [write_json(Path(folder) / "sensitivity.json", doc),
            write_arrays_h5(Path(folder) / "sensitivity.h5", arrays, {"benchcal_file": "sensitivity"})]


def save_tuning(folder: Path, doc: dict[str, Any], grid_sets: np.ndarray, grid_worst: np.ndarray,
                grid_attrs: dict[str, Any], tables: dict[str, Any] | None = None,
                curves: dict[str, np.ndarray] | None = None) -> list[Path]:
    """``tuning.json``, the grid's feasibility (``tuning_grid.h5``), and the tables.

    ``tables``: file name -> rows for a ``.json``, or (rows, columns) for a ``.csv``.  ``curves``: the
    closed-loop FRFs with the current and recommended gains (``tuning_curves.h5``).
    """
    out = [write_json(Path(folder) / "tuning.json", doc),
           write_arrays_h5(Path(folder) / "tuning_grid.h5", {"gains": grid_sets, "worst_margin": grid_worst},
                           grid_attrs)]
    if curves:
        out.append(write_arrays_h5(Path(folder) / "tuning_curves.h5", curves, {"benchcal_file": "tuning_curves"}))
    for name, table in (tables or {}).items():
        out.append(write_json(Path(folder) / name, table) if name.endswith(".json")
                   else write_csv_rows(Path(folder) / name, *table))
    return out


def save_paper(folder: Path, table: list[dict[str, Any]], columns: list[str], markdown: str,
               figures: dict[str, Any], page: tuple[str, Any] | None = None) -> list[Path]:
    """The paper comparison (``comparison.csv``, ``comparison.md``), its figures, and its page.

    ``page``: the HTML text and a ``write_pdf(path)`` of the page (``index.html``, ``report.pdf``).
    """
    out = [*save_figures(folder, figures), write_csv_rows(Path(folder) / "comparison.csv", table, columns),
           write_text_atomic(Path(folder) / "comparison.md", markdown)]
    if page is not None:
        out.append(write_text_atomic(Path(folder) / "index.html", page[0]))
        with atomic_path(Path(folder) / "report.pdf") as tmp:
            page[1](tmp)
        out.append(Path(folder) / "report.pdf")
    return out


def save_recommendation(folder: Path, rec: dict[str, Any]) -> list[Path]:
    """``recommendation.json`` and the tables that render from it (:mod:`pipeline.validate.recommend`).

    ``gains.csv`` with its units in ``gains.json``, and ``current_vs_recommended.csv`` where the drive's gains
    are known.  Without a calibration there are no gains to tabulate: the document alone.
    """
    from pipeline.validate.recommend import GAIN_TABLE_UNITS, comparison_rows, gain_rows

    folder = Path(folder)
    out = [write_json(folder / "recommendation.json", rec)]
    rows = gain_rows(rec)
    if rows:
        units = {**GAIN_TABLE_UNITS, **{k: "-" for r in rows for k in r if k.startswith("margin_")}}
        out += [write_csv_rows(folder / "gains.csv", rows, list(dict.fromkeys(k for r in rows for k in r))),
                write_json(folder / "gains.json", {"units": units, "rows": rows})]
    cur = comparison_rows(rec)
    if cur:
        out.append(write_csv_rows(folder / "current_vs_recommended.csv", cur, list(cur[0])))
    return out
