"""The stage contract: every campaign stage is ``run(store, settings, progress) -> StageOutcome``.

A stage loads from the :class:`~pipeline.io.campaign.CampaignStore`, computes with the numerical cores and
saves through the store; it never imports another stage.  The runner and the CLI call the same function.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

#: Progress callback of a stage: (item, done, total).
Progress = Callable[[str, int, int], None]


@dataclass
class StageOutcome:
    """What a stage did.

    Attributes
    ----------
    written : dict of str to Path
        Files written, by test id (per-test stages) or by what they hold.
    failed : dict of str to str
        Tests that failed, with their one-line errors; the others went on.
    skipped : list of str
        Tests of a kind the stage does not handle.
    warnings : dict of str to list of str
        Warnings per test.
    shared : dict of str to Path
        Files written for the campaign as a whole beside the per-test ones (ingest's ``logger.json``).
    note : str
        One line for the run's summary.
    value : object
        The stage's result, for the CLI to print (a fit, a validation, a table).
    """

    written: dict[str, Path] = field(default_factory=dict)
    failed: dict[str, str] = field(default_factory=dict)
    skipped: list[str] = field(default_factory=list)
    warnings: dict[str, list[str]] = field(default_factory=dict)
    shared: dict[str, Path] = field(default_factory=dict)
    note: str = ""
    value: Any = None

    @property
    def files(self) -> list[Path]:
        """Every file written, once each, in order."""
        return [Path(p) for p in dict.fromkeys([*self.written.values(), *self.shared.values()])]
