"""Stage ``tune``: brute-force PID calibration with its time-domain checks -> ``processed/NAME/tuning``.

The calibration is :func:`pipeline.tune.calibration.calibrate`; where its gain sets are evaluated (local
processes, a Dask cluster) is the caller's ``evaluator`` (:mod:`pipeline.runner.parallel`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from pipeline.errors import ConfigError
from pipeline.io.analyses import save_tuning
from pipeline.io.campaign import CampaignStore
from pipeline.io.config import load_params, load_requirements, read_toml
from pipeline.model.params import GearPair, all_forward_pairs, campaign_pairs
from pipeline.report import figures
from pipeline.stages.base import Progress, StageOutcome
from pipeline.tune.calibration import Calibration, calibrate
from pipeline.tune.grid import Evaluator, grid_from_mapping

#: Tuning modes: one pair, one gain set for all pairs, a gain set per pair.
TUNE_MODES = ("single", "robust", "scheduled")


@dataclass(frozen=True)
class TuneSettings:
    """Settings of the tune stage.

    The mode, the gear pairs (None: 5th/5th for ``single``, else all 36), the requirements and grid files (None: Table
    2 and the default grid), and the gain-set evaluator (None: serial).
    """

    mode: str = "robust"
    gears: tuple[GearPair, ...] | None = None
    requirements_file: Path | None = None
    grid_file: Path | None = None
    evaluator: Evaluator | None = None

    def __post_init__(self) -> None:
        """Check the mode."""
        if self.mode not in TUNE_MODES:
            msg = f"mode: expected one of {', '.join(TUNE_MODES)}, got {self.mode!r}"
            raise ConfigError(msg)


def analyse(params_file: Path | None, settings: TuneSettings, out: Path | None) -> tuple[Calibration, list[Path]]:
    """Calibrate; with ``out``, write ``tuning.json``, the grid's feasibility and the map figure there."""
    params = load_params(params_file)
    req = load_requirements(settings.requirements_file)
    grid = grid_from_mapping(read_toml(settings.grid_file), source=str(settings.grid_file)) \
        if settings.grid_file else None
    pairs = list(settings.gears) if settings.gears else \
        ([GearPair(5, 5)] if settings.mode == "single" else list(all_forward_pairs()))
    cal = calibrate(params, pairs, mode=settings.mode, requirements=req, grid=grid, evaluator=settings.evaluator)
    if out is None:
        return cal, []
    res = cal.result
    first = next(iter(res.gains.values()))
    fig = figures.tuning_map_figure(res.grid_sets, res.grid_worst, first,
                                    f"{settings.mode}: worst margin over {len(pairs)} gear pair(s)")
    attrs = {"columns": "kp, ki, kd, tf", "pairs": ", ".join(str(p) for p in pairs), "mode": settings.mode}
    return cal, save_tuning(out, cal.doc, res.grid_sets, res.grid_worst, attrs, {"tuning_map.svg": fig})


def run(store: CampaignStore, settings: TuneSettings = TuneSettings(mode="scheduled"),
        progress: Progress | None = None) -> StageOutcome:
    """Calibrate the campaign's closed-loop gear pairs on its best model.

    Calibrate the campaign's closed-loop gear pairs on its best model (``single`` over several pairs becomes
    ``scheduled``).
    """
    _, closed, _ = campaign_pairs(store.entries())
    if not closed:
        return StageOutcome(note="no closed-loop test: nothing to tune")
    mode = "scheduled" if settings.mode == "single" and len(closed) > 1 else settings.mode
    cal, files = analyse(store.model_params_file(),
                         TuneSettings(mode, tuple(closed), settings.requirements_file, None, settings.evaluator),
                         store.folder("tuning"))
    return StageOutcome(written={p.name: p for p in files}, value=cal,
                        note=("feasible" if cal.result.feasible else "NOT feasible") + f" ({mode})")
