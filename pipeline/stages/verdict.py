"""Stage ``verdict``: the campaign's verdict from its validation and calibration -> ``processed/NAME/verdict.json``.

The verdict is :func:`pipeline.validate.verdict.campaign_verdict`; ``benchcal run``, the report and the index
read the file this stage writes instead of deriving it again.
"""

from __future__ import annotations

from typing import Any

from pipeline.io.campaign import CampaignStore
from pipeline.stages.base import Progress, StageOutcome
from pipeline.validate.verdict import campaign_verdict


def run(store: CampaignStore, settings: Any = None, progress: Progress | None = None) -> StageOutcome:
    """Derive and write the verdict (the outcome's value); a stage that has not run counts as not run."""
    del settings, progress
    doc = campaign_verdict(store.load_validation(), store.load_tuning())
    out = StageOutcome(written={"verdict": store.save_verdict(doc)}, value=doc)
    out.note = "met" if doc["met"] else "not met: " + "; ".join(doc["unmet"])
    return out
