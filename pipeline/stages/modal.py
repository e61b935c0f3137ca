"""Stage ``modal``: open- and closed-loop modes of the campaign's gear pairs -> ``processed/NAME/modal``.

The table is :func:`pipeline.tune.analysis.modal_table` (closed-loop modes paired to open-loop ones by MAC).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pipeline.io.analyses import save_modal
from pipeline.io.campaign import CampaignStore
from pipeline.io.config import load_drive, load_params
from pipeline.model.drive import Drive
from pipeline.model.params import TABLE3, Gains, GearPair, campaign_pairs
from pipeline.stages.base import Progress, StageOutcome
from pipeline.tune.analysis import MODAL_COLUMNS, default_sweep, modal_table


@dataclass(frozen=True)
class ModalSettings:
    """The gear pairs (None: the default sweeps of Fig. 7-14) and the gains of the closed loop."""

    gears: tuple[GearPair, ...] | None = None
    gains: Gains = field(default=TABLE3)


def analyse(params_file: Path | None, settings: ModalSettings, out: Path | None, drive: Drive | None = None
            ) -> tuple[list[dict[str, Any]], list[Path]]:
    """The modal table; with ``out``, ``modal.csv`` there (``benchcal modal --out`` adds the sweep figures).

    ``drive``: the drive the closed loop runs through (None: the parameter file's ``[drive]``, else the ideal one).
    """
    pairs = list(settings.gears) if settings.gears is not None else default_sweep()
    drive = load_drive(None, params_file) if drive is None else drive
    rows = modal_table(load_params(params_file), pairs, settings.gains, drive)
    if out is None:
        return rows, []
    return rows, save_modal(out, rows, MODAL_COLUMNS)


def run(store: CampaignStore, settings: ModalSettings | None = None, progress: Progress | None = None
        ) -> StageOutcome:
    """Modes of every gear pair of the campaign's tests, closed loop with the gains the drive ran with."""
    pairs, _, gains = campaign_pairs(store.entries())
    if not pairs:
        return StageOutcome(note="no test: no gear pair to analyse")
    rows, files = analyse(store.model_params_file(), ModalSettings(tuple(pairs), gains), store.folder("modal"),
                          store.drive())
    return StageOutcome(written={p.name: p for p in files}, value=rows,
                        note=f"{len(rows)} modes over {len(pairs)} gear pair(s)")
