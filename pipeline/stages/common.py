"""What the per-test stages report: the files written and the tests that failed, were skipped or warned."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


@dataclass
class StageResult:
    """Files written, tests failed (with their errors), tests skipped, and warnings per test."""

    written: dict[str, Path] = field(default_factory=dict)
    failed: dict[str, str] = field(default_factory=dict)
    skipped: list[str] = field(default_factory=list)
    warnings: dict[str, list[str]] = field(default_factory=dict)


def find_excitation(entry: dict[str, Any], signal: str, kind: str) -> dict[str, Any] | None:
    """The test entry's excitation of ``signal`` of type ``kind`` (``log_chirp``, ``step``, ...), if any."""
    return next((e for e in entry.get("excitation", []) if e.get("signal") == signal and e.get("type") == kind),
                None)
