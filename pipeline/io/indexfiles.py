"""The cross-campaign index's files: which processed campaigns a path names, and the index written atomically.

``reports/index.html`` (self-contained, with the page's own sorting and filtering), ``index.pdf``,
``index.csv`` and ``index.json`` (one row per campaign), and ``drift.csv`` (per campaign and coefficient).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from pipeline.errors import ConfigError
from pipeline.io.atomic import atomic_path, write_text_atomic
from pipeline.io.campaign import CampaignStore
from pipeline.io.results import write_csv_rows, write_json

#: The columns of ``drift.csv``.
DRIFT_COLUMNS = ["campaign", "coefficient", "reference", "value", "change_pct", "z", "flagged", "note"]


def campaign_folders(paths: list[Path]) -> list[Path]:
    """The processed campaigns named: each folder, or the campaigns inside a root that holds several."""
    out: list[Path] = []
    for p in paths:
        p = Path(p)
        if not p.is_dir():
            msg = f"{p}: no such folder (expected a processed campaign such as processed/demo, or processed/)"
            raise ConfigError(msg)
        if CampaignStore.of_processed(p).logger_info():
            out.append(p)
            continue
        inner = sorted(q for q in p.iterdir() if q.is_dir() and CampaignStore.of_processed(q).logger_info())
        if not inner:
            msg = f"{p}: neither a processed campaign nor a folder of them (no logger.json)"
            raise ConfigError(msg)
        out += inner
    return list(dict.fromkeys(out))


def save_index(folder: Path, doc: Any, write_pdf: Callable[[Path], int], rows: list[dict[str, Any]],
               columns: list[str], drift: list[dict[str, Any]], machine: dict[str, Any]) -> list[Path]:
    """Write the index's HTML, PDF, CSV and JSON and the drift table into ``folder``, each atomically."""
    from pipeline.report.html import render_html

    folder = Path(folder)
    html = write_text_atomic(folder / "index.html", render_html(doc))
    with atomic_path(folder / "index.pdf") as tmp:
        write_pdf(tmp)
    return [html, folder / "index.pdf", write_csv_rows(folder / "index.csv", rows, columns),
            write_json(folder / "index.json", machine), write_csv_rows(folder / "drift.csv", drift, DRIFT_COLUMNS)]
