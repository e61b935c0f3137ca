"""Stage ``sensitivity``: families of the closed-loop FRFs -> ``processed/NAME/sensitivity``.

Stage ``sensitivity``: families of the closed-loop FRFs against gears and gains (Fig. 18-23) with their Table 2
metrics -> ``processed/NAME/sensitivity``.  The families are :func:`pipeline.tune.analysis.sensitivity_tables`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pipeline.io.analyses import save_sensitivity
from pipeline.io.campaign import CampaignStore
from pipeline.io.config import load_drive, load_params
from pipeline.model.drive import Drive
from pipeline.stages.base import Progress, StageOutcome
from pipeline.tune.analysis import Family, sensitivity_tables


def analyse(params_file: Path | None, out: Path, drive: Drive | None = None
            ) -> tuple[dict[str, dict[str, Any]], list[Path], list[Family]]:
    """Every family with its metrics (the document), written with its curves to ``out``, and the families.

    The figures are the report's (and ``benchcal sensitivity`` draws them from the families it returns).
    ``drive``: the drive the loop closes through (None: the parameter file's ``[drive]``, else the ideal one).
    """
    drive = load_drive(None, params_file) if drive is None else drive
    doc, arrays, families = sensitivity_tables(load_params(params_file), drive)
    return doc, save_sensitivity(out, doc, arrays), families


def run(store: CampaignStore, settings: None = None, progress: Progress | None = None) -> StageOutcome:
    """The families on the campaign's best model."""
    doc, files, _ = analyse(store.model_params_file(), store.folder("sensitivity"), store.drive())
    return StageOutcome(written={p.name: p for p in files}, value=doc, note=f"{len(doc)} families")
