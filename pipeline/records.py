"""The values that cross layers: logged topics, raw tests, channels, ingested test records, campaign summaries.

A logged topic and a raw test (what ``synth`` and a logger write), a channel and an ingested test record (what
``ingest`` writes and every later stage reads), and a processed campaign's summary (what ``index`` loads and
the index report shows).

Plain frozen containers of arrays with no behaviour beyond derived properties, so that the readers and
writers in :mod:`pipeline.io` and the numerical cores can share them without importing each other.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from pipeline.identify.drift import IdentifiedSet


@dataclass(frozen=True, eq=False)
class Channel:
    """A channel of a test on its own grid, in SI units (speeds in rad/s, torques in N m)."""

    name: str
    t0: float
    fs: float
    values: np.ndarray
    unit: str
    method: str            # how it was derived (for provenance)


@dataclass(frozen=True, eq=False)
class TestRecord:
    """One ingested test: SI signals on one uniform time base, its manifest entry and provenance."""

    test_id: str
    kind: str
    entry: dict
    fs: float
    t0: float
    signals: dict[str, Channel]
    provenance: dict

    @property
    def n(self) -> int:
        """Number of samples."""
        return next(iter(self.signals.values())).values.size

    def time(self) -> np.ndarray:
        """Sample times [s]."""
        return self.t0 + np.arange(self.n) / self.fs


@dataclass(frozen=True, eq=False)
class Topic:
    """Samples of one logged topic (in the logger's units).

    ``layout`` is ``"block"`` (messages of ``block_size`` samples, a start time and an interval) or
    ``"sample"`` (one message per sample, with the sample's own stamp ``t_ns`` and the logger's arrival
    stamp ``log_ns``).
    """

    name: str
    schema: str
    layout: str
    columns: dict[str, np.ndarray]
    units: dict[str, str]
    t_ns: np.ndarray
    log_ns: np.ndarray
    dt_ns: int = 0
    block_size: int = 0


@dataclass(frozen=True, eq=False)
class RawTest:
    """One test as logged: its manifest entry and its topics."""

    entry: dict[str, Any]
    topics: tuple[Topic, ...]
    #: the simulation the test was made from (a :class:`~pipeline.signals.benchtest.TestSimulation`)
    simulation: Any = field(repr=False)


@dataclass(frozen=True)
class CampaignSummary:
    """What the index shows of one processed campaign."""

    name: str
    date: str | None
    folder: Path
    report: Path | None                 # the campaign report, when it exists
    tests: int
    pairs: list[str]
    gains: dict[str, float] | None      # the drive's (the first closed-loop test's)
    recommended: dict[str, dict[str, float]]
    passed: bool | None                 # every requirement with the drive's gains (None: not validated)
    failed: list[str]
    margins: dict[str, float]           # requirement -> worst relative margin over the pairs (positive: met)
    identified: IdentifiedSet | None
    modal: list[dict[str, Any]] = field(default_factory=list)
    #: where ``date`` comes from: "manifest" ([campaign] date), "logs" (the earliest log's recorded start), None
    date_source: str | None = None
