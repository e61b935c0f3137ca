"""Render rows of values as an aligned text table, CSV or JSON (for the terminal and for files).

Every cell goes through :func:`pipeline.formatting.format_value`, as the reports' cells do.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Mapping, Sequence
from typing import Any

from pipeline.formatting import format_value


def _jsonable(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, Mapping):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_jsonable(x) for x in v]
    if hasattr(v, "item"):
        return _jsonable(v.item())
    return v


def to_json(data: Any) -> str:
    """JSON text; NaN and infinities become null (JSON has no such numbers)."""
    return json.dumps(_jsonable(data), indent=2) + "\n"


def to_csv(rows: Sequence[Mapping[str, Any]], columns: Sequence[str]) -> str:
    """CSV text with a header; floats written with full precision (repr)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([format_value(r[c], exact=True) for c in columns])
    return buf.getvalue()


def to_table(rows: Sequence[Mapping[str, Any]], columns: Sequence[str], digits: int = 6,
             headings: Sequence[str] | None = None) -> str:
    """Aligned plain-text table (right-aligned numbers); ``headings`` replace the column names on top."""
    cells = [[format_value(r[c], digits) for c in columns] for r in rows]
    heads = list(headings) if headings is not None else list(columns)
    widths = [max([len(h)] + [len(row[i]) for row in cells]) for i, h in enumerate(heads)]
    lines = ["  ".join(c.rjust(w) for c, w in zip(heads, widths, strict=True))]
    lines += ["  ".join(v.rjust(w) for v, w in zip(row, widths, strict=True)) for row in cells]
    return "\n".join(lines) + "\n"


def columns_csv(columns: Sequence[str], data: Sequence[Any]) -> str:
    """CSV of equal-length columns (``repr`` of each float, so that it reads back exactly) under a header."""
    import numpy as np

    table = np.column_stack([np.asarray(d, dtype=float) for d in data])
    lines = [",".join(columns)] + [",".join(format_value(float(v), exact=True) for v in row) for row in table]
    return "\n".join(lines) + "\n"
