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


def load_manifest(folder: Path) -> dict[str, Any]:
    """Read and check ``folder/campaign.toml``: the format header, and that ``topics``, ``channels`` and
    ``tests`` have the right shape.  Per-test problems (a missing file, a bad gear) are left to the stage,
    so that one bad test does not stop the others.

    Raises
    ------
    ConfigError
        The manifest is missing, not TOML, or not a benchcal campaign.
    """
    from pipeline.errors import ConfigError  # noqa: PLC0415
    from pipeline.io.config import read_toml  # noqa: PLC0415

    path = Path(folder) / MANIFEST_NAME
    if not Path(folder).is_dir():
        msg = f"{folder}: no such campaign folder"
        raise ConfigError(msg)
    doc = read_toml(path)
    if doc.get("format") != FORMAT_NAME:
        msg = f"{path}: key 'format' must be {FORMAT_NAME!r}, got {doc.get('format')!r}"
        raise ConfigError(msg)
    if doc.get("version") != FORMAT_VERSION:
        msg = f"{path}: key 'version' must be {FORMAT_VERSION}, got {doc.get('version')!r}"
        raise ConfigError(msg)
    for key, kind in (("topics", dict), ("channels", dict), ("tests", list)):
        if not isinstance(doc.get(key, kind()), kind):
            msg = f"{path}: key {key!r} must be a {'table' if kind is dict else 'array of tables'}"
            raise ConfigError(msg)
    for name, ch in doc.get("channels", {}).items():
        if not isinstance(ch, dict) or not isinstance(ch.get("field"), str) or "unit" not in ch:
            msg = f"{path}: channel {name!r} needs 'field' (a string) and 'unit' ('topic' too, except for CSV)"
            raise ConfigError(msg)
    ids = []
    for i, t in enumerate(doc.get("tests", [])):
        if not isinstance(t, dict) or not isinstance(t.get("id"), str) or not t["id"]:
            msg = f"{path}: tests[{i}] needs an 'id' (a non-empty string)"
            raise ConfigError(msg)
        ids.append(t["id"])
    dup = {x for x in ids if ids.count(x) > 1}
    if dup:
        msg = f"{path}: duplicate test id {sorted(dup)[0]!r}"
        raise ConfigError(msg)
    if not ids:
        msg = f"{path}: no [[tests]] entries"
        raise ConfigError(msg)
    doc["_folder"] = str(Path(folder))
    return doc
