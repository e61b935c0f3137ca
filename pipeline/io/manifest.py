"""The campaign manifest, ``campaign.toml`` (layout in ``docs/raw-format.md``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import tomli_w

from pipeline.io.atomic import write_text_atomic

MANIFEST_NAME = "campaign.toml"
FORMAT_NAME = "benchcal-campaign"
FORMAT_VERSION = 1


def write_manifest(folder: Path, doc: dict[str, Any]) -> Path:
    """Write ``doc`` as ``folder/campaign.toml`` (atomically), adding the format header."""
    full = {"format": FORMAT_NAME, "version": FORMAT_VERSION, **doc}
    return write_text_atomic(Path(folder) / MANIFEST_NAME, tomli_w.dumps(full))
