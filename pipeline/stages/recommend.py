"""Stage ``recommend``: the gains to set and what they change -> ``processed/NAME/recommendation.json``, ``gains.csv``.

The recommendation is :func:`pipeline.validate.recommend.recommendation`, from the calibration, the
validation and the HiL comparison where they have run; the closing lines of ``benchcal run``, the report's
first page, the gain tables and the index render the file this stage writes.
"""

from __future__ import annotations

from typing import Any

from pipeline.io.campaign import CampaignStore
from pipeline.stages.base import Progress, StageOutcome
from pipeline.validate.recommend import recommendation


def run(store: CampaignStore, settings: Any = None, progress: Progress | None = None) -> StageOutcome:
    """Build and write the recommendation (the outcome's value); what has not run is left out of it."""
    del settings, progress
    rec = recommendation(store.load_tuning(), store.load_validation(), store.load_hil_summary())
    files = store.save_recommendation(rec)
    set_on = [p["pair"] for p in rec["pairs"] if (p.get("recommended") or {}).get("gains")]
    none = [p["pair"] for p in rec["pairs"] if p.get("recommended") and not p["recommended"]["gains"]]
    note = (f"gains to set for {len(set_on)} pair(s)" if rec["calibrated"] else "not calibrated: no gains to set")
    if none:
        note += f"; none meet {', '.join(none)}"
    return StageOutcome(written={p.name: p for p in files}, value=rec, note=note)
