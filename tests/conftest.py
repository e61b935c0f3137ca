"""Shared fixtures."""

from __future__ import annotations

from pathlib import Path

import pytest

SHARED = Path(__file__).resolve().parents[1].parent / "shared"


@pytest.fixture
def thirdparty() -> Path:
    """Folder of third-party log files (``../shared/data/thirdparty``)."""
    path = SHARED / "data" / "thirdparty"
    if not path.is_dir():
        pytest.fail(f"third-party data not found at {path}")
    return path
