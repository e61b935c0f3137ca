"""Stage ``hil_compare``: HiL manoeuvres with the current and the recommended gains -> ``processed/NAME/hil``.

For every gear pair with a closed-loop test and a recommendation (``tuning.json``), the manoeuvres of
:data:`~pipeline.hil.compare.COMPARE_MANEUVERS` run with the engine and vehicle models in the loop of the
campaign's best model, once with each gain set (:func:`pipeline.hil.compare.compare_gains`), through the
drive the calibration was made for (``tuning.json``'s ``drive``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import ConfigError
from pipeline.hil.compare import COMPARE_MANEUVERS, METRIC_UNITS, CompareRun, compare_gains
from pipeline.hil.simulate import MANEUVER_NAMES
from pipeline.io.campaign import CampaignStore
from pipeline.io.hilpresets import load_engine, load_losses, load_vehicle
from pipeline.model.params import Gains, GearPair
from pipeline.stages.base import Progress, StageOutcome

#: The columns of ``hil_compare.csv``.
COLUMNS = ["pair", "gains", "kp", "ki", "kd", "tf", "maneuver", *METRIC_UNITS]


@dataclass(frozen=True)
class HilCompareSettings:
    """The manoeuvres, and the engine, vehicle and loss presets or files (None: gasoline, midsize, wet-dct)."""

    maneuvers: tuple[str, ...] = COMPARE_MANEUVERS
    engine: str | Path | None = None
    vehicle: str | Path | None = None
    losses: str | Path | None = None

    def __post_init__(self) -> None:
        """Check the manoeuvre names."""
        bad = [m for m in self.maneuvers if m not in MANEUVER_NAMES]
        if bad or not self.maneuvers:
            msg = f"--maneuvers: expected some of {', '.join(MANEUVER_NAMES)}, got {', '.join(bad) or 'none'}"
            raise ConfigError(msg)


def _arrays(runs: list[CompareRun]) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    for c in runs:
        key, r = f"{c.pair}/{c.maneuver}/{c.gains_label}", c.result
        out.update({f"{key}/t": r.t, f"{key}/T6": r.T6, f"{key}/speed_error": r.omega[:, 5] - r.omega_ref,
                    f"{key}/wheel_torque": r.wheel_torque, f"{key}/engine_rpm": r.omega[:, 0] * 30 / np.pi})
    return out


def run(store: CampaignStore, settings: HilCompareSettings | None = None, progress: Progress | None = None
        ) -> StageOutcome:
    """Compare the current and the recommended gains in HiL manoeuvres, per closed-loop gear pair."""
    settings = settings or HilCompareSettings()
    tuning = store.load_tuning()
    if tuning is None:
        return StageOutcome(note="no calibration: no recommended gains to compare")
    pairs = [p for p in tuning.get("current", {}) if p in tuning["gains"]]
    if not pairs:
        return StageOutcome(note="no closed-loop test: no current gains to compare")
    params = store.model_params()
    drive = store.tuning_drive()
    engine, vehicle = load_engine(settings.engine), load_vehicle(settings.vehicle)
    losses = load_losses(settings.losses)
    runs: list[CompareRun] = []
    for i, label in enumerate(pairs):
        sets = {"current": Gains(**tuning["current"][label]["gains"]),
                "recommended": Gains(**tuning["gains"][label])}
        runs += compare_gains(params, GearPair.parse(label), sets, vehicle, engine, losses, settings.maneuvers,
                              drive=drive, rate=1.0 / drive.sample_time_s if drive.sampled else 1000.0)
        if progress is not None:
            progress(label, i + 1, len(pairs))
    rows = [c.row() for c in runs]
    doc: dict[str, Any] = {"pairs": pairs, "maneuvers": list(settings.maneuvers), "units": METRIC_UNITS,
                           "engine": engine.kind, "drive": drive.to_mapping(), "rows": rows,
                           "events": {c.maneuver: c.t_event for c in runs}}
    files = store.save_hil_compare(doc, rows, COLUMNS, _arrays(runs))
    return StageOutcome(written={p.name: p for p in files}, value=rows,
                        note=f"{len(settings.maneuvers)} manoeuvre(s) x 2 gain sets over {len(pairs)} pair(s)")
