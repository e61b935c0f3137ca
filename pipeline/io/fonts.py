"""Where the fonts are that the PDF is set in: matplotlib's own DejaVu files, found without importing it."""

from __future__ import annotations

import importlib.util
from pathlib import Path


def dejavu_dirs() -> list[str]:
    """The folder of matplotlib's DejaVu fonts (``mpl-data/fonts/ttf``), or none where it is not installed.

    The figures' SVG text is set in DejaVu Sans, and so is the PDF's body; looking the folder up through the
    package's location spares the report's process the import of matplotlib (its figures are drawn by the
    worker processes).
    """
    spec = importlib.util.find_spec("matplotlib")
    roots = list(spec.submodule_search_locations or []) if spec else []
    found = [Path(r) / "mpl-data" / "fonts" / "ttf" for r in roots]
    return [str(p) for p in found if (p / "DejaVuSans.ttf").is_file()]
