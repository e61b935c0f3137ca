"""Test plans on disk: ``benchcal plan`` writes one (TOML), ``benchcal synth --plan`` reads it back."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import tomli_w

from pipeline.errors import ConfigError
from pipeline.io.atomic import write_text_atomic
from pipeline.io.config import read_toml

PLAN_HEADER = ("# benchcal test plan: the [[tests]] tables are campaign.toml test entries (docs/raw-format.md);\n"
               "# 'benchcal synth FOLDER --plan THIS_FILE' simulates the planned campaign (docs/plan.md)\n")


def save_plan(path: Path, doc: dict[str, Any]) -> Path:
    """Write a plan document as TOML, atomically."""
    return write_text_atomic(Path(path), PLAN_HEADER + tomli_w.dumps(doc))


def load_plan(path: Path) -> dict[str, Any]:
    """A plan document; refuses a file with no ``[[tests]]`` or a test without its keys (naming the file)."""
    doc = read_toml(path)
    tests = doc.get("tests")
    if not isinstance(tests, list) or not tests:
        msg = f"{path}: a plan needs [[tests]] tables (write one with 'benchcal plan')"
        raise ConfigError(msg)
    for i, t in enumerate(tests):
        keys = ("id", "kind", "g1", "g2", "duration_s", "excitation")
        missing = [k for k in keys if not isinstance(t, dict) or k not in t]
        if missing:
            msg = f"{path}: tests[{i}] needs {', '.join(repr(k) for k in missing)}"
            raise ConfigError(msg)
    return doc
