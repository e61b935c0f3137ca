"""Stage ``tune``: brute-force PID calibration with its time-domain checks -> ``processed/NAME/tuning``.

The calibration is :func:`pipeline.tune.calibration.calibrate` (a described bench's: ``benchtune``); where its
gain sets are evaluated (local processes, a Dask cluster) is the caller's ``evaluator`` (``runner.parallel``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from pipeline.errors import ConfigError
from pipeline.io.analyses import save_tuning
from pipeline.io.benchfile import DEFAULT_BENCH, load_bench
from pipeline.io.campaign import CampaignStore
from pipeline.io.config import load_drive, load_params, load_requirements, read_toml
from pipeline.io.results import read_arrays_h5
from pipeline.model.bench import Bench
from pipeline.model.benchfrf import BenchModel
from pipeline.model.drive import Drive
from pipeline.model.params import Gains, GearPair, all_forward_pairs, campaign_pairs, entry_gains
from pipeline.stages.base import Progress, StageOutcome
from pipeline.tune import MODES as TUNE_MODES
from pipeline.tune.benchtune import calibrate_bench, current_gains
from pipeline.tune.calibration import Calibration, UncertaintySettings, calibrate, comparison_curves
from pipeline.tune.grid import GAIN_DIGITS, Evaluator, grid_from_mapping
from pipeline.tune.uncertainty import ParameterUncertainty


@dataclass(frozen=True)
class TuneSettings:
    """Settings of the tune stage.

    The mode, the gear pairs (None: 5th/5th for ``single``, else all 36), the requirements and grid files (None: Table
    2 and the default grid), the gain-set evaluator (None: serial), the most gain sets the drive holds (None: the
    mode's), the rounds of widening the grid at its edges, and the damping's uncertainty: the fit file to take it
    from (the stage takes the campaign's), Monte Carlo draws, and whether to tune for the worst case over its 95 %
    region; the drive's parameter resolution in significant digits, which the chosen gains are rounded to; and a
    drive file (:mod:`pipeline.model.drive`; None: the bench file's ``[drive]``, else the ideal drive).
    """

    mode: str = "robust"
    gears: tuple[GearPair, ...] | None = None
    requirements_file: Path | None = None
    grid_file: Path | None = None
    evaluator: Evaluator | None = None
    max_sets: int | None = None
    widen: int = 0
    fit_file: Path | None = None
    draws: int = 400
    worst_case: bool = False
    digits: int = GAIN_DIGITS
    drive_file: Path | None = None

    def __post_init__(self) -> None:
        """Check the mode and the counts."""
        if self.mode not in TUNE_MODES:
            msg = f"mode: expected one of {', '.join(TUNE_MODES)}, got {self.mode!r}"
            raise ConfigError(msg)
        if self.max_sets is not None and self.max_sets < 1:
            msg = f"--max-sets: expected at least 1 gain set, got {self.max_sets}"
            raise ConfigError(msg)
        if self.draws < 10:
            msg = f"--draws: expected at least 10 Monte Carlo draws, got {self.draws}"
            raise ConfigError(msg)


def _uncertainty(settings: TuneSettings, fit: tuple[dict[str, Any], dict[str, Any]] | None
                 ) -> UncertaintySettings | None:
    if fit is None and settings.fit_file is not None:
        fit = read_arrays_h5(settings.fit_file)
    model = ParameterUncertainty.from_fit(*fit) if fit is not None else None
    if model is None:
        if settings.worst_case:
            msg = "--worst-case: needs the fit's intervals (--fit processed/NAME/model/fit.h5, or a fitted campaign)"
            raise ConfigError(msg)
        return None
    return UncertaintySettings(model, draws=settings.draws, worst_case=settings.worst_case)


def analyse(params_file: Path | None, settings: TuneSettings, out: Path | None, *,
            fit: tuple[dict[str, Any], dict[str, Any]] | None = None, current: dict[str, Gains] | None = None,
            plant: str | None = None, progress: Progress | None = None, drive: Drive | None = None
            ) -> tuple[Calibration, list[Path]]:
    """Calibrate; with ``out``, write ``tuning.json``, the grid's feasibility and the comparison curves there.

    ``plant`` names the parameter file in the results (default: its path, or Table 1).  The gain tables are
    the recommendation's (:func:`pipeline.io.analyses.save_recommendation`); the map of the grid is the
    report's figure (``benchcal tune`` draws it beside these files).  ``drive``: the drive the loop closes
    through (None: ``settings.drive_file``, else the parameter file's ``[drive]``, else the ideal drive).
    """
    params = load_params(params_file)
    if drive is None:
        drive = load_drive(settings.drive_file, params_file)
    req = load_requirements(settings.requirements_file)
    grid = grid_from_mapping(read_toml(settings.grid_file), source=str(settings.grid_file)) \
        if settings.grid_file else None
    pairs = list(settings.gears) if settings.gears else \
        ([GearPair(5, 5)] if settings.mode == "single" else list(all_forward_pairs()))
    cal = calibrate(params, pairs, mode=settings.mode, requirements=req, grid=grid, evaluator=settings.evaluator,
                    max_sets=settings.max_sets, widen=settings.widen, uncertainty=_uncertainty(settings, fit),
                    current=current, digits=settings.digits, progress=progress, drive=drive)
    cal.doc["plant"] = plant or ("Table 1" if params_file is None else str(params_file))
    if out is None:
        return cal, []
    res = cal.result
    attrs = {"columns": "kp, ki, kd, tf", "pairs": ", ".join(str(p) for p in pairs), "mode": settings.mode}
    return cal, save_tuning(out, cal.doc, res.grid_sets, res.grid_worst, attrs,
                            curves=comparison_curves(params, cal.doc, drive=drive))


def run(store: CampaignStore, settings: TuneSettings = TuneSettings(mode="scheduled"),
        progress: Progress | None = None) -> StageOutcome:
    """Calibrate the campaign's closed-loop gear pairs on its best model, with the fit's uncertainty.

    ``single`` over several pairs becomes ``scheduled``; the gains each closed-loop test ran with are the
    current ones that the recommendation is compared with.
    """
    if (bench := store.described_bench()) is not None:
        return _tune_described(store, bench, settings, progress)
    entries = store.entries()
    _, closed, _ = campaign_pairs(entries)
    if not closed:
        return StageOutcome(note="no closed-loop test: nothing to tune")
    mode = "scheduled" if settings.mode == "single" and len(closed) > 1 else settings.mode
    current = {str(GearPair(e["g1"], e["g2"])): g for e in entries if (g := entry_gains(e)) is not None}
    params_file = store.model_params_file()
    cal, files = analyse(params_file, replace(settings, mode=mode, gears=tuple(closed), grid_file=None),
                         store.folder("tuning"), fit=store.load_fit(), current=current,
                         plant=store.params_source(params_file), progress=progress,
                         drive=load_drive(settings.drive_file) if settings.drive_file else store.drive())
    res = cal.result
    note = (f"every pair passes with {len(res.sets)} gain set(s)" if res.feasible else
            f"NOT feasible on {sum(w < 0 for w in res.worst_margin.values())} of {len(res.pairs)} pair(s)")
    return StageOutcome(written={p.name: p for p in files}, value=cal, note=f"{note} ({mode})")


def _tune_described(store: CampaignStore, bench: Bench, settings: TuneSettings, progress: Progress | None
                    ) -> StageOutcome:
    """A described bench's calibration (:func:`pipeline.tune.benchtune.calibrate_bench`), on its fitted values."""
    if not (current := current_gains(bench, store.entries())):
        return StageOutcome(note="no closed-loop test: nothing to tune")
    model = BenchModel(bench, store.identified_values())
    res, doc = calibrate_bench(model, current, load_bench(DEFAULT_BENCH), mode=settings.mode, digits=settings.digits,
                               requirements=load_requirements(settings.requirements_file), max_sets=settings.max_sets,
                               evaluator=settings.evaluator, progress=progress)
    files = save_tuning(store.folder("tuning"), doc, res.grid_sets, res.grid_worst, {"columns": "kp, ki, kd, tf",
                        "pairs": ", ".join(map(str, current)), "mode": res.mode})
    return StageOutcome(written={p.name: p for p in files}, value=res, note=doc["summary"])
