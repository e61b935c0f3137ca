"""The cross-campaign index's files: which processed campaigns a path names, and the index written atomically.

``reports/index.html`` (self-contained, with the page's own sorting and filtering), ``index.pdf``,
``index.csv`` and ``index.json`` (one row per campaign), and ``drift.csv`` (per campaign and coefficient).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pipeline.errors import ConfigError
from pipeline.io.atomic import atomic_path, write_text_atomic
from pipeline.io.results import write_csv_rows, write_json

#: The columns of ``drift.csv``.
DRIFT_COLUMNS = ["campaign", "coefficient", "reference", "value", "change_pct", "z", "flagged", "note"]


def campaign_folders(paths: list[Path]) -> tuple[list[Path], list[tuple[Path, str]]]:
    """The processed campaigns named, and the folders inside a root that are not campaigns.

    Each path is a processed campaign, or a root that holds several; a folder inside a root that is no
    campaign is returned with the reason (said, not skipped in silence).

    A campaign folder inside a root that is a symlink resolving outside the root is refused unless
    ``--follow-symlinks``; two campaigns of the same name (from two roots) are refused, since their
    reports and rows would be confused.

    Raises
    ------
    ConfigError
        A path that is no folder, a root with no campaign, a symlink out of its root, or a name twice.
    """
    from pipeline.io.guard import follow_symlinks

    out: list[Path] = []
    unreadable: list[tuple[Path, str]] = []
    for p in paths:
        p = Path(p)
        if not p.is_dir():
            msg = f"{p}: no such folder (expected a processed campaign such as processed/demo, or processed/)"
            raise ConfigError(msg)
        if (p / "logger.json").exists() or (p / "tests").is_dir():
            out.append(p)
            continue
        inner = []
        for q in sorted(p.iterdir()):
            if q.name.startswith(".") or not q.is_dir():
                continue
            if q.is_symlink() and not follow_symlinks() and p.resolve() not in q.resolve().parents:
                msg = f"{q}: a symlink to {q.resolve()}, outside {p}; pass --follow-symlinks to allow it"
                raise ConfigError(msg)
            if (q / "logger.json").is_file():
                inner.append(q)
            else:
                unreadable.append((q, "not a processed campaign (no logger.json)"))
        if not inner:
            msg = f"{p}: neither a processed campaign nor a folder of them (no logger.json)"
            raise ConfigError(msg)
        out += inner
    out = list(dict.fromkeys(out))
    seen: dict[str, Path] = {}
    for q in out:
        name = q.resolve().name if q.name in ("", ".", "..") else q.name
        if name in seen:
            msg = (f"two campaigns named {name!r}: {seen[name]} and {q} (their reports would overwrite each other); "
                   "index them separately or rename one")
            raise ConfigError(msg)
        seen[name] = q
    return out, unreadable


def indexed_campaigns(folder: Path) -> list[str]:
    """The campaigns of the index already in ``folder`` (its ``index.json``).

    [] where there is none, or it does not read (it is about to be replaced either way).
    """
    path = Path(folder) / "index.json"
    try:
        doc = json.loads(path.read_text(encoding="utf-8")) if path.is_file() else {}
        return [str(c["campaign"]) for c in doc.get("campaigns", []) if isinstance(c, dict) and "campaign" in c]
    except (OSError, ValueError, TypeError, AttributeError):
        return []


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
